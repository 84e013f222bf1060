"""Learning settings: ``configs/learning.toml`` with command-line overrides."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

from learning.hmm_gmr import DEFAULT_TIME_BASE
from learning.retarget import RetargetSettings
from motionmesh.config import config_dir, file_from_toml
from motionmesh.errors import ConfigError


#: The most HMM states a model may have: the paper's tasks take 10 to 20, our rule one per 0.4 s
#: (a minute-long task: 150); more is a job that would hold the learning service for hours.
MAX_STATES = 200
#: The most Baum-Welch iterations (the left-right initialisation converges within ~20).
MAX_ITERATIONS = 1000


@dataclass(frozen=True)
class LearnSettings:
    """How demonstrations become a model (paper sec. II-B).

    Attributes:
        n_states: HMM states; 0 (default) chooses about one per 0.4 s of motion (at least 4),
            because the paper finds results highly sensitive to it and a fixed count
            over-smooths long tasks and over-fits short ones; a positive number: that many;
            ``"auto"`` chooses among counts around that rule the one whose GMR best predicts a
            demonstration left out (:mod:`learning.state_count`; the box learns in 16-18 s
            instead of 10-12). Not the default: the fewer states it picks (box 10 instead of 14,
            clap 6 instead of 12) bring back the exact GMR variance's pulse at the state
            boundaries (its correlation with the entropy of h(t): box 0.26 -> 0.77, clap
            0.50 -> 0.69), and the experiments' findings held 13 / 10 against 12 / 10 (2 seeds).
            With fewer than 3 demonstrations ``"auto"`` takes the rule's count (and says so).
        n_iter: Baum-Welch iterations; the left-right initialisation converges within ~20.
        min_covar: covariance floor, m^2; (1 mm)^2 so near-constant distances cannot make a
            state degenerate.
        time_base: ``aligned`` (default): each frame at its phase from dynamic time warping
            onto the repetitions' mean (:mod:`learning.alignment`, the paper's ref. [4]), so
            that timing differences do not become variance (box, 5 demos: mean variance
            2.9e-4 -> 8.7e-5) and the weights do not pulse at the HMM's state boundaries (the
            mean relative variance's correlation with the entropy of h(t): 0.87 -> 0.26);
            ``normalized`` stretches each repetition linearly onto the mean duration, which
            blurs the prototype (the box's joint prototype peaks at 2.37 rad/s, against 2.95
            aligned and 3.0-3.4 in each demonstration); ``absolute`` seconds.
        weight_exponent: gamma of f(P) = (P / median P)^gamma in eq. 4; 0.5 turns a 10^4 spread
            of variances into 10^2 between weights.
        weight_dynamic_range: weights are clipped to [1/r, r] times the median.
        weight_basis: ``precision`` (default; eq. 3: W from S_t) or ``movement``: W from S_t
            over each edge's own temporal variance
            (:func:`learning.weighting.movement_relative_variance`), so that the edges the
            demonstrations merely held still do not top the weights. Not the default: those
            edges carry the posture, and without them the robot bows deeper; in PyBullet it
            tilted past 20 degrees (the fall line then) or slid its soles in 3 of 9 box runs over 3 seeds (4 of 9
            aligned), against 0 of 9 with ``precision``.
        retarget: the retargeting IK's parameters.
    """

    n_states: int | str = 0
    n_iter: int = 30
    min_covar: float = 1e-6
    time_base: str = DEFAULT_TIME_BASE
    weight_exponent: float = 0.5
    weight_dynamic_range: float = 1e3
    weight_basis: str = "precision"
    retarget: RetargetSettings = field(default_factory=RetargetSettings)

    def __post_init__(self):
        from learning.hmm_gmr import TIME_BASES

        try:
            object.__setattr__(self, "n_states", _n_states(self.n_states))
        except ValueError as exc:
            raise ConfigError(f"learning settings: {exc}") from None
        if isinstance(self.n_iter, bool) or not isinstance(self.n_iter, int):
            raise ConfigError(f"learning settings: n_iter must be a whole number, got {self.n_iter!r}")
        for name in ("min_covar", "weight_exponent", "weight_dynamic_range"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ConfigError(f"learning settings: {name} must be a finite number, got {value!r}")
        if self.n_states != "auto" and self.n_states < 0 or self.n_iter < 1 or self.min_covar <= 0:
            raise ConfigError("learning settings: n_states >= 0, n_iter >= 1 and min_covar > 0 are required")
        if self.n_states != "auto" and self.n_states > MAX_STATES or self.n_iter > MAX_ITERATIONS:
            raise ConfigError(f"learning settings: at most {MAX_STATES} states and {MAX_ITERATIONS} iterations "
                              f"(a job of 10^6 states would hold the service for days)")
        if self.time_base not in TIME_BASES:
            raise ConfigError("learning settings: time_base must be 'normalized', 'absolute' or 'aligned', "
                              f"not {self.time_base!r}")
        if self.weight_basis not in ("precision", "movement"):
            raise ConfigError(f"learning settings: weights.basis must be 'precision' or 'movement', "
                              f"not {self.weight_basis!r}")
        if not (self.weight_exponent > 0 and self.weight_dynamic_range >= 1):
            raise ConfigError("learning settings: weights.exponent > 0 and weights.dynamic_range >= 1 are required")

    def resolved_states(self, durations_s: list[float], min_frames: int) -> int:
        """The state count to use: ``n_states``, or :func:`learning.hmm_gmr.suggest_n_states`
        (``"auto"`` starts its candidates there)."""
        if isinstance(self.n_states, int) and self.n_states > 0:
            return self.n_states
        from learning.hmm_gmr import suggest_n_states

        return suggest_n_states(durations_s, min_frames)


@dataclass(frozen=True)
class HmmTable:
    """``[hmm]`` of ``learning.toml``: :class:`LearnSettings`' fields of the same names."""

    n_states: int | str = LearnSettings.n_states
    n_iter: int = LearnSettings.n_iter
    min_covar: float = LearnSettings.min_covar
    time_base: str = LearnSettings.time_base


@dataclass(frozen=True)
class WeightsTable:
    """``[weights]`` of ``learning.toml``: :class:`LearnSettings`' ``weight_<key>`` fields."""

    exponent: float = LearnSettings.weight_exponent
    dynamic_range: float = LearnSettings.weight_dynamic_range
    basis: str = LearnSettings.weight_basis


@dataclass(frozen=True)
class LearningFile:
    """The tables of ``learning.toml`` (every key optional: :class:`LearnSettings`' default stands)."""

    hmm: HmmTable = field(default_factory=HmmTable)
    weights: WeightsTable = field(default_factory=WeightsTable)
    retarget: RetargetSettings = field(default_factory=RetargetSettings)


def load_learn_settings(path: Path | None = None, **overrides) -> LearnSettings:
    """Settings from ``learning.toml`` (or ``path``), then ``overrides`` that are not None.

    The file goes through the services' loader (:func:`motionmesh.config.file_from_toml`): an
    unknown table or key, or a value of the wrong type, is one :class:`ConfigError` naming the
    file and the key (a misspelt ``n_state = 8`` must not learn with the default)."""
    source = path or config_dir() / "learning.toml"
    table = file_from_toml(source, LearningFile)
    hmm, weights = table.hmm, table.weights
    known = {f.name for f in fields(LearnSettings)}
    try:
        settings = LearnSettings(n_states=hmm.n_states, n_iter=hmm.n_iter, min_covar=hmm.min_covar,
                                 time_base=hmm.time_base, weight_exponent=weights.exponent,
                                 weight_dynamic_range=weights.dynamic_range, weight_basis=weights.basis,
                                 retarget=table.retarget)
    except ConfigError as exc:  # the file's values
        raise ConfigError(f"{source}: {exc}") from None
    given = {k: v for k, v in overrides.items() if v is not None and k in known}
    try:
        return replace(settings, **given)
    except ConfigError as exc:  # the caller's overrides (a command's flags, a job's settings)
        raise ConfigError(f"{exc} (given: {', '.join(f'{k} = {v!r}' for k, v in given.items())})") from None


def _n_states(value) -> int | str:
    """An int, or ``"auto"`` (a ValueError otherwise)."""
    if value == "auto":
        return "auto"
    if isinstance(value, bool) or not isinstance(value, (int, str)):
        raise ValueError(f"n_states must be a whole number or 'auto', got {value!r}")
    try:
        return int(value)
    except ValueError:
        raise ValueError(f"n_states must be a whole number or 'auto', got {value!r}") from None
