"""Asking the running system on the wire: a JSON query, the bridge's meta (every service that
needs the robot's static facts waits for it the same way), the learning service's newest
model, and whether a service's liveliness token is visible."""

from __future__ import annotations

import threading
import time

from motionmesh.errors import MotionMeshError
from motionmesh.wire import decode_json, encode_json, keys


def service_zids(session, service: str, timeout_s: float = 0.5) -> set[str]:
    """The Zenoh ids of the running instances of ``service``: each service's liveliness token
    ends with its session's id (``alive/<service>/<name>-<zid>``)."""
    zids = set()
    for reply in session.liveliness().get(keys.alive_any(service), timeout=timeout_s):
        if reply.ok is not None:
            zids.add(str(reply.ok.key_expr).rsplit("/", 1)[-1].rsplit("-", 1)[-1])
    return zids


def replier_zid(reply) -> str:
    """The Zenoh id of the session that sent ``reply``."""
    replier = reply.replier_id
    return "" if replier is None else str(getattr(replier, "zid", replier))


def query_json(session, key: str, payload: dict | None = None, timeout_s: float = 2.0,
               service: str | None = None) -> dict | None:
    """The first JSON reply to a query on ``key``, or None if nobody answered in time. With
    ``service``, only a reply from a session that holds one of that service's liveliness tokens
    counts: a peer answering beside the real service (a forged meta, say) is passed over. Every
    reply is heard (no consolidation: Zenoh would keep one per key, perhaps the forger's)."""
    import zenoh

    allowed = None if service is None else service_zids(session, service)
    replies = session.get(key, payload=None if payload is None else encode_json(payload), timeout=timeout_s,
                          consolidation=zenoh.ConsolidationMode.NONE)
    for reply in replies:
        if reply.ok is None or (allowed is not None and replier_zid(reply) not in allowed):
            continue
        return decode_json(reply.ok.payload.to_bytes(), f"reply of {key}")
    return None


def wait_for_meta(session, robot: str, timeout_s: float, stop: threading.Event) -> dict:
    """The bridge's meta, asking until it answers (a controller may start before its robot)."""
    deadline = time.monotonic() + timeout_s
    while not stop.is_set():
        meta = query_json(session, keys.robot_meta(robot), timeout_s=1.0, service="bridge")
        if meta is not None:
            return meta
        if time.monotonic() > deadline:
            raise MotionMeshError(f"no robot bridge for {robot!r} answered within {timeout_s:g} s "
                                  f"(is `motionmesh bridge` running on the same Zenoh endpoint?)")
        time.sleep(0.2)
    raise MotionMeshError("stopped before the robot bridge answered")


#: Until a service has a model, it asks the learning service for the newest this often, s: the
#: first ask can reach no learning service (not up yet, or not yet routed on a loaded machine,
#: where a lockstep run then waited forever) and a publication before the subscription is lost.
MODEL_ASK_PERIOD_S = 1.0


def token_alive(session, key: str, timeout_s: float = 0.5) -> bool:
    """A liveliness token matching ``key`` is visible from ``session`` (its service reachable)."""
    return any(reply.ok is not None for reply in session.liveliness().get(key, timeout=timeout_s))


def ask_for_newest_model(session, robot: str, task: str, take, timeout_s: float = 2.0, raw: bool = False) -> None:
    """Ask the learning service for the newest model of (``robot``, ``task``) without waiting:
    ``take(bytes)`` gets each reply of a session holding a learning service's token on a Zenoh
    thread (``raw``: ``take(sample)``, the reply's
    sample, to check its key and size before its bytes are copied). Asking on a closing session
    does nothing."""
    import zenoh

    try:
        learning = service_zids(session, "learning")
    except Exception:  # the session closed meanwhile (stopping)
        return

    def on_reply(reply):
        if reply.ok is not None and replier_zid(reply) in learning:  # the learning service's, not a forger's
            take(reply.ok if raw else reply.ok.payload.to_bytes())

    try:
        session.get(keys.model_latest(robot, task), on_reply, timeout=timeout_s,
                    consolidation=zenoh.ConsolidationMode.NONE)
    except Exception:  # the session closed meanwhile (stopping)
        pass
