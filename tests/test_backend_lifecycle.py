"""The backend lifecycle (ros2_control's): every transition it allows, and every one it refuses.

A fake backend records which hooks ran, so a refused call is seen to run no hook at all (a
guard that raised after the hook had already touched the hardware would still be a bug).
"""

from __future__ import annotations

import numpy as np
import pytest

from robot_bridge.backend import LifecycleError, LifecycleState, RobotBackend, RobotState

U, I, A, F = (LifecycleState.UNCONFIGURED, LifecycleState.INACTIVE, LifecycleState.ACTIVE,
              LifecycleState.FINALIZED)


class RecordingBackend(RobotBackend):
    kind = "fake"

    def __init__(self):
        super().__init__(("a", "b"))
        self.calls: list[str] = []

    def _on_configure(self):
        self.calls.append("configure")

    def _on_activate(self):
        self.calls.append("activate")

    def _on_deactivate(self):
        self.calls.append("deactivate")

    def _on_shutdown(self):
        self.calls.append("shutdown")

    def _read(self):
        self.calls.append("read")
        z = np.zeros(2)
        return RobotState(0, 0.0, z, z, np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))

    def _write(self, targets, seq):
        self.calls.append("write")
        self.written = (list(targets), seq)
        return True

    def _step(self):
        self.calls.append("step")


def backend_in(state: LifecycleState) -> RecordingBackend:
    be = RecordingBackend()
    path = {U: [], I: ["configure"], A: ["configure", "activate"], F: ["shutdown"]}[state]
    for call in path:
        getattr(be, call)()
    be.calls.clear()
    assert be.lifecycle_state is state
    return be


def call(be: RecordingBackend, name: str):
    if name == "write":
        return be.write([0.0, 0.0], seq=0)
    return getattr(be, name)()


# (call, state it is made in) -> (state after, hooks that ran), or None where it is refused.
ALLOWED = {
    ("configure", U): (I, ["configure"]),
    ("activate", I): (A, ["activate"]),
    ("deactivate", A): (I, ["deactivate"]),
    ("shutdown", U): (F, []),  # nothing was acquired, nothing to release
    ("shutdown", I): (F, ["shutdown"]),
    ("shutdown", A): (F, ["deactivate", "shutdown"]),
    ("shutdown", F): (F, []),  # idempotent
    ("read", I): (I, ["read"]),
    ("read", A): (A, ["read"]),
    ("write", A): (A, ["write"]),
    ("step", A): (A, ["step"]),
}
CALLS = ("configure", "activate", "deactivate", "shutdown", "read", "write", "step")
CASES = [(c, s) for c in CALLS for s in (U, I, A, F)]


@pytest.mark.parametrize("name, state", CASES, ids=[f"{c}-in-{s.value}" for c, s in CASES])
def test_each_call_in_each_state(name, state):
    be = backend_in(state)
    outcome = ALLOWED.get((name, state))
    if outcome is None:
        with pytest.raises(LifecycleError) as exc:
            call(be, name)
        assert str(exc.value) == f"RecordingBackend.{name}() needs state " + {
            "configure": "unconfigured", "activate": "inactive", "deactivate": "active",
            "read": "inactive or active", "write": "active", "step": "active",
        }[name] + f", not {state.value}"
        assert be.calls == [] and be.lifecycle_state is state  # refused before any hook ran
    else:
        after, hooks = outcome
        call(be, name)
        assert be.lifecycle_state is after and be.calls == hooks


def test_a_full_cycle_and_a_restart():
    be = RecordingBackend()
    be.configure()
    be.activate()
    be.read()
    be.write([0.1, 0.2])
    be.step()
    be.deactivate()
    be.activate()  # inactive -> active again, as after a hold
    be.shutdown()
    assert be.calls == ["configure", "activate", "read", "write", "step", "deactivate", "activate",
                        "deactivate", "shutdown"]


def test_context_manager_configures_activates_and_shuts_down():
    with RecordingBackend() as be:
        assert be.lifecycle_state is A
    assert be.lifecycle_state is F and be.calls == ["configure", "activate", "deactivate", "shutdown"]


def test_context_manager_shuts_down_on_error():
    be = RecordingBackend()
    with pytest.raises(RuntimeError, match="boom"):
        with be:
            raise RuntimeError("boom")
    assert be.lifecycle_state is F and be.calls[-2:] == ["deactivate", "shutdown"]


def test_write_passes_targets_and_seq_through_and_the_properties_hold():
    be = RecordingBackend()
    be.configure()
    be.activate()
    assert be.write([0.1, -0.2], seq=7) is True
    assert be.written == ([0.1, -0.2], 7)
    be.write([0.3, 0.4])
    assert be.written == ([0.3, 0.4], None)  # None: "the current state"
    assert be.joint_names == ("a", "b") and be.period_s == 0.005 and isinstance(be.period_s, float)


def test_joint_names_are_kept_as_a_tuple_and_the_period_as_given():
    be = RecordingBackend.__new__(RecordingBackend)
    RobotBackend.__init__(be, ["x", "y", "z"], period_s=1)
    assert be.joint_names == ("x", "y", "z") and be.period_s == 1.0 and type(be.period_s) is float


def test_period_must_be_positive():
    with pytest.raises(ValueError, match="period_s must be > 0, got 0"):
        RobotBackend.__init__(RecordingBackend.__new__(RecordingBackend), ("a",), period_s=0.0)
