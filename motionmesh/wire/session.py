"""Zenoh sessions on the embedded defaults (docs/wire.md, "Sessions").

Every service is a Zenoh peer that connects to one endpoint (default
:data:`DEFAULT_ENDPOINT`, held by ``motionmesh up``'s supervisor) and listens on loopback only,
on a port the system picks: the peers then find each other through that endpoint (gossip) and
talk directly, multicast scouting is off, and nothing listens beyond 127.0.0.1. A user's own
Zenoh config file (JSON5) replaces all of this, e.g. to reach a router on another machine.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from motionmesh.errors import ConfigError

#: The placeholder the first shipped passwords carried: a config or credentials file holding one
#: is refused (``motionmesh acl init`` makes real ones).
PLACEHOLDER_PASSWORD = "change-me"
#: Where the running system's peers meet (``MOTIONMESH_ZENOH_ENDPOINT`` overrides it).
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
LOOPBACK_ANY_PORT = "tcp/127.0.0.1:0"


def free_endpoint() -> str:
    """A loopback endpoint on a port free right now (for a supervisor, a bench or a test that
    must listen on a port nobody else uses)."""
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{sock.getsockname()[1]}"


def default_endpoint() -> str:
    return os.environ.get("MOTIONMESH_ZENOH_ENDPOINT", DEFAULT_ENDPOINT)


def session_config(connect: str | None = None, listen: str | None = LOOPBACK_ANY_PORT,
                   config_file: str | os.PathLike | None = None):
    """A ``zenoh.Config``: a peer that connects to ``connect`` (default: :func:`default_endpoint`;
    "" = to nobody) and listens on ``listen`` (loopback, any port; the supervisor passes the
    endpoint itself). ``config_file``: a Zenoh JSON5 config used as it is instead."""
    import zenoh

    if config_file is not None:
        path = Path(config_file)
        if not path.is_file():
            raise ConfigError(f"Zenoh config {path} does not exist")
        try:
            config = zenoh.Config.from_file(str(path))
        except Exception as exc:  # zenoh raises its own error type with the parser's message, on lines
            said = " ".join(line.strip() for line in str(exc).split(" at /")[0].splitlines() if line.strip())
            raise ConfigError(f"Zenoh config {path}: {said[:300]}") from None
        _refuse_placeholder(config, path)
        return config
    connect = default_endpoint() if connect is None else connect
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("connect/endpoints", json.dumps([connect] if connect else []))
    config.insert_json5("listen/endpoints", json.dumps([listen] if listen else []))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "true")
    return config


def _refuse_placeholder(config, path: Path) -> None:
    """A config whose password, or whose credentials file, holds the placeholder is refused."""
    try:
        auth = json.loads(config.get_json("transport/auth/usrpwd"))
    except Exception:  # no such section
        return
    if not isinstance(auth, dict):
        return
    texts = [(str(auth.get("password") or ""), str(path))]
    dictionary = auth.get("dictionary_file")
    if dictionary:
        try:
            texts.append((Path(dictionary).read_text(), str(dictionary)))
        except OSError as exc:
            raise ConfigError(f"Zenoh config {path}: its credentials file {dictionary} cannot be read ({exc.strerror})")
    for text, where in texts:
        if PLACEHOLDER_PASSWORD in text:
            raise ConfigError(f"{where} holds a placeholder password ('...-{PLACEHOLDER_PASSWORD}'): make real "
                              f"credentials with `motionmesh acl init DIR`")


def open_session(connect: str | None = None, listen: str | None = LOOPBACK_ANY_PORT,
                 config_file: str | os.PathLike | None = None):
    """``zenoh.open`` on :func:`session_config`; a one-line :class:`ConfigError` if it fails
    (e.g. the endpoint's port is taken)."""
    import zenoh

    config = session_config(connect, listen, config_file)
    try:
        return zenoh.open(config)
    except Exception as exc:
        raise ConfigError(f"cannot open a Zenoh session (connect {connect or 'nobody'}, listen {listen}): {exc}") from None


def router_config(listen: str = DEFAULT_ENDPOINT, config_file: str | os.PathLike | None = None):
    """A ``zenoh.Config`` for a Zenoh router (``motionmesh router``) listening on ``listen``
    (loopback by default: ``tcp/0.0.0.0:7447`` opens it to other machines), or ``config_file``
    used as it is. Services reach it as clients (``configs/zenoh/client.json5``): each talks to
    the router only, never to another service directly."""
    import zenoh

    if config_file is not None:
        return session_config(config_file=config_file)
    config = zenoh.Config()
    config.insert_json5("mode", '"router"')
    config.insert_json5("listen/endpoints", json.dumps([listen]))
    config.insert_json5("connect/endpoints", "[]")
    config.insert_json5("scouting/multicast/enabled", "false")
    # its admin space, read-only: who is connected (``@/<router id>/router``: sessions, whatami)
    config.insert_json5("adminspace", '{"enabled": true, "permissions": {"read": true, "write": false}}')
    return config


class Router:
    """A Zenoh router in this process, until :meth:`stop` (zenoh-python's router mode: for users
    without ``zenohd``)."""

    def __init__(self, listen: str = DEFAULT_ENDPOINT, config_file: str | os.PathLike | None = None):
        import threading

        self.listen, self.config_file = listen, config_file
        self.config = router_config(listen, config_file)  # a bad file: one line before anything opens
        self.stop_event = threading.Event()
        self.zid: str | None = None

    def run(self) -> None:
        import zenoh

        try:
            session = zenoh.open(self.config)
        except Exception as exc:
            where = self.config_file or self.listen
            reason = str(exc).split(" at /")[0]  # without the Rust source line
            raise ConfigError(f"cannot start a Zenoh router on {where}: {reason}") from None
        try:
            self.zid = str(session.info.zid())
            endpoints = json.loads(self.config.get_json("listen/endpoints"))
            if isinstance(endpoints, dict):  # per mode: { router: [...], peer: [...] }
                endpoints = endpoints.get("router") or []
            listening = ", ".join(endpoints) or "nothing"
            source = f" (config {self.config_file})" if self.config_file else ""
            print(f"router {self.zid} listening on {listening}{source}", flush=True)
            self.stop_event.wait()
        finally:
            session.close()

    def stop(self) -> None:
        self.stop_event.set()
