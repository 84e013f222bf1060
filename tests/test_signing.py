"""Signed models (issue 24, part 5): ed25519 over a model's id, detached from the file; keys made
by ``motionmesh keys init``; ``learn --sign-key`` writes the signature beside the model,
``model info`` shows the signer, ``learning-service --add`` serves it with the model."""

import json
import os

import pytest

from motionmesh.app.cli import main
from motionmesh.errors import ConfigError
from motionmesh.signing import check_signature, generate_keys, load_signer, public_key, read_signature


def test_a_signature_holds_for_its_model_id_only_and_only_for_a_trusted_key(tmp_path, box_model):
    private, public = generate_keys(tmp_path)
    assert oct(private.stat().st_mode & 0o777) == "0o600"
    signer = load_signer(private)
    assert public_key(str(public)) == signer.public_hex == public_key(signer.public_hex.upper())
    trusted = frozenset([signer.public_hex])
    signature = signer.sign(box_model.model_id)
    assert check_signature(box_model.model_id, signature, trusted) is None
    other_id = ("0" if box_model.model_id[0] != "0" else "1") + box_model.model_id[1:]
    assert "does not match" in check_signature(other_id, signature, trusted)  # a changed, re-sealed model
    assert check_signature(box_model.model_id, None, trusted) == "unsigned"
    assert "does not trust" in check_signature(box_model.model_id, signature, frozenset())
    forged = {**signature, "signature": "00" * 64}
    assert "does not match" in check_signature(box_model.model_id, forged, trusted)
    with pytest.raises(ConfigError, match="not overwritten"):
        generate_keys(tmp_path)


@pytest.mark.parametrize("setup, said", [
    (lambda p: p.write_text("not a key"), "not an unencrypted PEM private key"),
    (lambda p: None, "not found"),
])
def test_a_bad_signing_key_is_one_line(tmp_path, setup, said):
    path = tmp_path / "bad.key"
    setup(path)
    with pytest.raises(ConfigError, match=said):
        load_signer(path)


def test_a_private_key_others_may_read_is_refused(tmp_path):
    private, _ = generate_keys(tmp_path)
    os.chmod(private, 0o644)
    with pytest.raises(ConfigError, match="chmod 600"):
        load_signer(private)


def test_learn_signs_beside_the_model_and_model_info_names_the_signer(tmp_path, capsys):
    from learning.demos.generate import generate_demonstrations

    assert main(["keys", "init", str(tmp_path / "keys")]) == 0
    demos = generate_demonstrations("clap", tmp_path / "demos", count=2, seed=0)
    out = tmp_path / "clap.mmm"
    assert main(["learn", "--demos", *map(str, demos), "--scenario", "clap", "--out", str(out), "--quiet",
                 "--sign-key", str(tmp_path / "keys" / "motionmesh.key")]) == 0
    assert "signed" in capsys.readouterr().out
    signer = (tmp_path / "keys" / "motionmesh.pub").read_text().strip()
    assert read_signature(out)["signer"] == signer
    assert main(["model", "info", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["signed_by"] == signer
    signature = read_signature(out)
    (tmp_path / "clap.mmm.sig").write_text(json.dumps({**signature, "signature": "11" * 64}))
    assert main(["model", "info", str(out), "--json"]) == 0
    assert "NOT VALID" in json.loads(capsys.readouterr().out)["signed_by"]


def test_the_learning_service_serves_an_added_models_signature_and_signs_with_its_own_key(tmp_path, box_model):
    from learning.service import LearningConfig, LearningService
    from motionmesh.model_artifact import save_model
    from motionmesh.signing import write_signature

    keys = tmp_path / "keys"
    offline = load_signer(generate_keys(keys, "offline")[0])
    path = save_model(box_model, tmp_path / "box.mmm")
    write_signature(path, offline.sign(box_model.model_id))
    unsigned = LearningService(LearningConfig(store=str(tmp_path / "store")))
    unsigned.store.add(box_model, read_signature(path))
    header = unsigned._header(box_model)
    assert check_signature(box_model.model_id, header["signature"], frozenset([offline.public_hex])) is None
    own = LearningService(LearningConfig(store=str(tmp_path / "store2"), sign_key=str(keys / "offline.key")))
    own.store.add(box_model)
    assert own._header(box_model)["signature"]["signer"] == offline.public_hex
