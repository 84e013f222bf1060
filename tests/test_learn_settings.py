"""Learning settings from TOML (``configs/learning.toml``, ``motionmesh learn --config``): every
table and key is checked, so a misspelt key never learns with the default."""

import pytest

from learning.settings import LearnSettings, load_learn_settings
from motionmesh.errors import ConfigError


def write(tmp_path, text):
    path = tmp_path / "learning.toml"
    path.write_text(text)
    return path


def test_the_shipped_file_is_the_defaults():
    assert load_learn_settings() == LearnSettings()


def test_a_file_sets_what_it_names(tmp_path):
    settings = load_learn_settings(write(tmp_path, "[hmm]\nn_states = 8\n[weights]\nexponent = 1.0\n"
                                                   "[retarget]\ndamping = 0.01\n"))
    assert (settings.n_states, settings.weight_exponent, settings.retarget.damping) == (8, 1.0, 0.01)
    assert settings.n_iter == LearnSettings().n_iter


@pytest.mark.parametrize("text, words", [
    ("[hmm]\nn_state = 8\n", "[hmm]: unknown key 'n_state' (known: n_states,"),
    ("[weights]\nexponant = 1.0\n", "[weights]: unknown key 'exponant'"),
    ("[retarget]\ndamp = 0.1\n", "[retarget]: unknown key 'damp'"),
    ("[hmm]\nn_iter = 2.5\n", "[hmm] n_iter must be int"),
    ("[hmm]\nn_states = \"many\"\n", "n_states must be a whole number or 'auto'"),
    ("[hmms]\nn_states = 8\n", "unknown table [hmms] (known: hmm, weights, retarget)"),
    ("hmm = 3\n", "[hmm] must be a table"),
    ("[hmm]\nn_iter = 0\n", "n_iter >= 1"),
    ("[hmm]\ntime_base = \"warped\"\n", "time_base must be 'normalized', 'absolute' or 'aligned'"),
])
def test_bad_files_are_one_clear_error(tmp_path, text, words):
    with pytest.raises(ConfigError) as error:
        load_learn_settings(write(tmp_path, text))
    assert words in str(error.value) and "\n" not in str(error.value)


def test_the_shipped_file_lists_every_key_of_every_table_so_every_field_is_reachable_from_a_file():
    from learning.settings import LearningFile
    from motionmesh.config import config_dir
    from tests.test_service_config import _fields, _table_keys

    listed = _table_keys(f"[file]\n{(config_dir() / 'learning.toml').read_text()}")
    missing = [f"[{table.removeprefix('file.')}] {name}" for table, name in _fields(LearningFile, "file")
               if name not in listed.get(table.removeprefix("file."), set())]
    assert not missing, f"configs/learning.toml does not list {missing}"


def test_a_scenario_file_lists_every_key_a_scenario_may_set():
    from motionmesh.config import ScenarioFile, config_dir
    from tests.test_service_config import _fields, _table_keys

    listed = {}
    for task in ("box", "clap"):  # the box's places and furniture; the clap's seat
        for table, keys in _table_keys("[scenario]\n" + (config_dir() / "scenarios" / f"{task}.toml").read_text()).items():
            listed.setdefault(table, set()).update(keys)
    missing = [f"{table} {name}" for table, name in _fields(ScenarioFile, "scenario")
               if name not in listed.get(table.removeprefix("scenario."), listed["scenario"])]
    assert not missing, f"configs/scenarios/box.toml and clap.toml do not list {missing}"
