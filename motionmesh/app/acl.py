"""``motionmesh acl init DIR``: a Zenoh router's access control that denies by default, with
allow rules on exact keys (docs/wire.md, "Who may send what"), and fresh credentials.

Authority is the router's: a sample carries no user, so each rule names the users that may do
one thing on one key. Per key, the user that publishes (or serves) it is allowed its ``put``
(``declare_queryable``, ``reply``) coming in; those that listen (or ask) are allowed their
``declare_subscriber`` (``query``) coming in and the samples (replies) going out to them. Nothing
else passes: not a put on a wildcard or a prefix (it lies inside no allowed key), not a meta
answered by anyone but the bridge, not a liveliness token of a service by another service's user.
Each client's learning jobs are held to :data:`JOBS_PER_CLIENT_PER_MINUTE` by the router.
Liveliness subscriptions and queries (``motionmesh/alive/**``) are wildcards by design, open to
every user.

It writes ``router.json5`` (the router: ``motionmesh router --zenoh-config DIR/router.json5``),
``credentials.txt`` and one client config per user (``<user>.json5``: ``up --zenoh-config DIR``
gives each service its own), each with a password of 128 random bits, mode 0600.
"""

from __future__ import annotations

import json
import os
import secrets
from pathlib import Path

from motionmesh.errors import ConfigError
from motionmesh.wire import keys

#: Learning jobs one client session may send per minute, held by the router (its downsampling of
#: each link's incoming queries on the jobs key): a query names no sender the service could
#: trust, the router knows each link; one client's flood is dropped before it uses the learning
#: service's own rate (``jobs_per_minute``), which the others share. A job learns for seconds
#: to minutes: one in 5 s is plenty for a person or ``up``.
JOBS_PER_CLIENT_PER_MINUTE = 12

#: The users: one per service, ``up`` (the supervisor's own session) and the operator (a person's
#: commands: status, estop, reset, motion, jobs).
USERS = ("bridge", "controller", "learning", "recorder", "up", "operator")


def _rules(robot: str, controllers: tuple[str, ...], tasks: tuple[str, ...]) -> list[tuple[str, list, dict]]:
    """(key expressions, publishers or servers, {listener or asker: ...}) per flow kind, as
    (kind, keys, owners, others): kind ``pub`` (put / declare_subscriber) or ``query``
    (declare_queryable, reply / query)."""
    state, command = keys.robot_state(robot), keys.robot_command(robot)
    status, estop, meta, reset = (keys.robot_status(robot), keys.robot_estop(robot), keys.robot_meta(robot),
                                  keys.robot_reset(robot))
    models = [keys.model(robot, task) for task in tasks]
    latest = [keys.model_latest(robot, task) for task in tasks]
    control = [keys.controller_control(name) for name in controllers]
    telemetry = [keys.controller_telemetry(name) for name in controllers]
    return [
        ("pub", [state], ["bridge"], ["controller", "recorder", "up"]),
        ("pub", [command], ["controller"], ["bridge", "recorder", "up"]),
        ("pub", [status], ["bridge"], ["recorder", "up", "operator", "controller"]),
        ("pub", [estop], ["operator", "controller", "up"], ["bridge"]),
        ("pub", models, ["learning"], ["controller", "recorder", "up"]),
        ("pub", [keys.learning_progress()], ["learning"], ["up", "operator", "controller"]),
        ("pub", telemetry, ["controller"], ["recorder", "up", "operator"]),
        ("query", [meta], ["bridge"], ["controller", "recorder", "up", "operator"]),
        ("query", [reset], ["bridge"], ["operator"]),
        ("query", latest, ["learning"], ["controller", "recorder", "up"]),
        ("query", [keys.learning_jobs()], ["learning"], ["operator", "up"]),
        ("query", control, ["controller"], ["operator"]),
    ]


def access_control(robot: str, controllers: tuple[str, ...], tasks: tuple[str, ...]) -> dict:
    """The router's ``access_control`` section (module docstring)."""
    rules, policies = [], []

    def allow(rule_id: str, messages: list, flows: list, key_exprs: list, users: list) -> None:
        rules.append({"id": rule_id, "permission": "allow", "flows": flows, "messages": messages,
                      "key_exprs": key_exprs})
        policies.append({"rules": [rule_id], "subjects": [f"user {user}" for user in users]})

    for k, (kind, key_exprs, owners, others) in enumerate(_rules(robot, controllers, tasks)):
        if not key_exprs:
            continue
        if kind == "pub":
            allow(f"r{k} publish", ["put"], ["ingress"], key_exprs, owners)
            allow(f"r{k} routed to publishers", ["declare_subscriber"], ["egress"], key_exprs, owners)
            allow(f"r{k} subscribe", ["declare_subscriber"], ["ingress"], key_exprs, others)
            allow(f"r{k} delivered", ["put"], ["egress"], key_exprs, others)
        else:
            allow(f"r{k} serve", ["declare_queryable", "reply"], ["ingress"], key_exprs, owners)
            allow(f"r{k} asked", ["query"], ["egress"], key_exprs, owners)
            allow(f"r{k} ask", ["query"], ["ingress"], key_exprs, others)
            allow(f"r{k} answered", ["reply", "declare_queryable"], ["egress"], key_exprs, others)
    # the learning service serves every robot's and task's newest model from one queryable
    # (keys.MODELS_LATEST_ALL); its replies and the queries it gets are on the exact keys above
    allow("latest served", ["declare_queryable"], ["ingress"], [keys.MODELS_LATEST_ALL], ["learning"])
    # liveliness: each service's token by its own user; everyone may watch and ask (wildcards by design)
    for service in ("bridge", "controller", "learning", "recorder"):
        allow(f"token of {service}", ["liveliness_token"], ["ingress"], [f"{keys.ROOT}/alive/{service}/*"], [service])
    everyone = list(USERS)
    allow("tokens seen", ["liveliness_token", "declare_liveliness_subscriber", "liveliness_query", "reply"],
          ["egress"], [keys.ALIVE_ALL], everyone)
    allow("tokens watched", ["declare_liveliness_subscriber", "liveliness_query"], ["ingress"], [keys.ALIVE_ALL],
          everyone)
    subjects = [{"id": f"user {user}", "usernames": [user]} for user in USERS]
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def _write_private(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.unlink(missing_ok=True)
    descriptor = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(descriptor, "w") as handle:
        handle.write(text)
    os.replace(tmp, path)


def write_certificates(folder: Path, host: str) -> dict[str, Path]:
    """A certificate authority of this deployment's own and the router's certificate (for
    ``host`` and the loopback), PEM, the keys mode 0600: ``ca.pem``, ``router.pem``,
    ``router.key``. Ten years; made again with ``acl init --force``."""
    import datetime
    import ipaddress

    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    now = datetime.datetime.now(datetime.timezone.utc)
    ca_key, router_key = ec.generate_private_key(ec.SECP256R1()), ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "motionmesh deployment CA")])
    ca = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name).public_key(ca_key.public_key())
          .serial_number(x509.random_serial_number()).not_valid_before(now)
          .not_valid_after(now + datetime.timedelta(days=3650))
          .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
          .sign(ca_key, hashes.SHA256()))
    names = {"localhost", host}
    alternatives = []
    for name in sorted(names):
        try:
            alternatives.append(x509.IPAddress(ipaddress.ip_address(name)))
        except ValueError:
            alternatives.append(x509.DNSName(name))
    alternatives.append(x509.IPAddress(ipaddress.ip_address("127.0.0.1")))
    router = (x509.CertificateBuilder().subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, host)]))
              .issuer_name(ca_name).public_key(router_key.public_key()).serial_number(x509.random_serial_number())
              .not_valid_before(now).not_valid_after(now + datetime.timedelta(days=3650))
              .add_extension(x509.SubjectAlternativeName(list(dict.fromkeys(alternatives))), critical=False)
              .sign(ca_key, hashes.SHA256()))
    paths = {"ca": folder / "ca.pem", "certificate": folder / "router.pem", "key": folder / "router.key"}
    _write_private(paths["ca"], ca.public_bytes(serialization.Encoding.PEM).decode())
    _write_private(paths["certificate"], router.public_bytes(serialization.Encoding.PEM).decode())
    _write_private(paths["key"], router_key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                                          serialization.NoEncryption()).decode())
    return paths


def write_acl(folder, robot: str, controllers: tuple[str, ...] = ("main",), tasks: tuple[str, ...] = ("box",),
              listen: str = "tcp/127.0.0.1:7447", connect: str | None = None, force: bool = False,
              tls: bool = False) -> dict[str, Path]:
    """The router's config, the credentials and a client config per user in ``folder``; their
    paths. ``tls``: the links are TLS (the endpoints ``tls/HOST:PORT``), with a certificate
    authority and the router's certificate made here; clients check the router's name."""
    from motionmesh.config import check_task_name

    for name in (robot, *controllers, *tasks):
        check_task_name(name, "a robot's, controller's or task's name")
    if tls:
        protocol, _, address = listen.partition("/")
        if protocol not in ("tcp", "tls") or ":" not in address:
            raise ConfigError(f"--tls needs an endpoint PROTOCOL/HOST:PORT, got {listen!r}")
        listen = f"tls/{address}"
        connect = None if connect is None else "tls/" + connect.partition("/")[2]
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if (folder / "router.json5").exists() and not force:
        raise ConfigError(f"{folder / 'router.json5'} exists: another folder, or --force to write new credentials")
    certificates = write_certificates(folder, listen.partition("/")[2].rsplit(":", 1)[0]) if tls else {}
    passwords = {user: secrets.token_urlsafe(16) for user in [*USERS, "router"]}
    credentials = folder / "credentials.txt"
    _write_private(credentials, "".join(f"{user}:{passwords[user]}\n" for user in USERS))
    router = {
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "scouting": {"multicast": {"enabled": False}},
        "adminspace": {"enabled": False},
        "transport": {"auth": {"usrpwd": {"user": "router", "password": passwords["router"],
                                          "dictionary_file": str(credentials.resolve())}}},
        "access_control": access_control(robot, tuple(controllers), tuple(tasks)),
        "downsampling": [{"id": "jobs per client", "flows": ["ingress"], "messages": ["query"],
                          "rules": [{"key_expr": keys.learning_jobs(), "freq": JOBS_PER_CLIENT_PER_MINUTE / 60.0}]}],
    }
    if tls:
        router["transport"]["link"] = {"tls": {"listen_private_key": str(certificates["key"].resolve()),
                                               "listen_certificate": str(certificates["certificate"].resolve()),
                                               "root_ca_certificate": str(certificates["ca"].resolve())}}
    paths = {"router": folder / "router.json5", "credentials": credentials, **certificates}
    header = (f"// written by `motionmesh acl init` for robot {robot}, controllers {', '.join(controllers)}, "
              f"tasks {', '.join(tasks)}: deny by default\n")
    _write_private(paths["router"], header + json.dumps(router, indent=2) + "\n")
    for user in USERS:
        client = {"mode": "client", "connect": {"endpoints": [connect or listen]},
                  "scouting": {"multicast": {"enabled": False}},
                  "transport": {"auth": {"usrpwd": {"user": user, "password": passwords[user]}}}}
        if tls:  # the router's certificate checked against this deployment's authority, and its name
            client["transport"]["link"] = {"tls": {"root_ca_certificate": str(certificates["ca"].resolve()),
                                                   "verify_name_on_connect": True}}
        paths[user] = folder / f"{user}.json5"
        _write_private(paths[user], f"// user {user} of {folder / 'router.json5'}\n" + json.dumps(client, indent=2) + "\n")
    return paths
