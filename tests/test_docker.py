"""docker/: what can be checked without a Docker engine: the compose file parses, each service's
command is a real command line of ours, every mounted file exists and loads, the endpoints
agree, and the image copies every package the project installs."""

import json
import re
import tomllib
from importlib.metadata import version
from pathlib import Path

import pytest
import yaml
import zenoh

from motionmesh.app.cli import build_parser


ROOT = Path(__file__).resolve().parents[1]
DOCKER = ROOT / "docker"
IMAGE_ROOT = "/opt/motionmesh"  # the Dockerfile's WORKDIR: the repository's files live there


@pytest.fixture(scope="module")
def compose() -> dict:
    return yaml.safe_load((DOCKER / "compose.yaml").read_text())


def _ours(compose) -> dict:
    return {name: s for name, s in compose["services"].items() if s.get("image") == "motionmesh:latest"}


def _repo_path(image_path: str) -> Path:
    assert image_path.startswith(IMAGE_ROOT + "/"), image_path
    return ROOT / image_path[len(IMAGE_ROOT) + 1:]


def test_every_service_runs_a_real_command_line_of_ours(compose):
    services = _ours(compose)
    assert {"learning-service", "bridge", "controller", "recorder"} <= set(services)
    parser = build_parser()
    for name, service in services.items():
        args = parser.parse_args(service["command"])  # argparse exits on anything it does not know
        assert callable(args.handler), name


def test_every_config_a_service_is_given_exists_and_loads(compose):
    from motionmesh.app.up import check_services_config

    for name, service in _ours(compose).items():
        command = service["command"]
        for flag, value in zip(command, command[1:]):
            if flag == "--config":
                check_services_config(str(_repo_path(value)))  # a bad key or value raises
            elif flag == "--zenoh-config":
                zenoh.Config.from_file(str(_repo_path(value)))
    for service in compose["services"].values():
        for volume in service.get("volumes", []):
            source = volume.split(":")[0]
            if source.startswith("."):  # a bind mount: the file or folder is in the repository
                assert (DOCKER / source).exists(), volume


def test_the_services_reach_the_router_the_compose_file_runs(compose):
    router = compose["services"]["router"]
    assert re.fullmatch(r"eclipse/zenoh:1\.\d+\.\d+", router["image"])
    # the router runs the Zenoh release the services' eclipse-zenoh package speaks
    assert router["image"].split(":")[1] == version("eclipse-zenoh")
    config_mount = next(v for v in router["volumes"] if v.split(":")[1] == router["command"][1])
    router_config = zenoh.Config.from_file(str(DOCKER / config_mount.split(":")[0]))
    assert json.loads(router_config.get_json("mode")) == "router"
    ports = {e.rsplit(":", 1)[1] for e in json.loads(router_config.get_json("listen/endpoints"))}
    assert ports == {p.split(":")[0] for p in router["ports"]}
    for name, service in _ours(compose).items():
        command = service["command"]
        if "--zenoh-config" not in command:
            continue
        client = zenoh.Config.from_file(str(_repo_path(command[command.index("--zenoh-config") + 1])))
        assert json.loads(client.get_json("mode")) == "client", name
        for endpoint in json.loads(client.get_json("connect/endpoints")):
            host, port = endpoint.removeprefix("tcp/").rsplit(":", 1)
            assert host in compose["services"] and port in ports, (name, endpoint)


def test_the_model_learned_once_is_the_one_the_robot_runs(compose):
    services = compose["services"]

    def value(service, flag):
        command = services[service]["command"]
        return command[command.index(flag) + 1]

    model = value("learn", "--out")
    assert value("bridge", "--scene-model") == model and value("controller", "--model") == model
    assert value("learn", "--demos") == value("demos", "--out")
    for service in ("bridge", "controller"):
        assert services[service]["depends_on"]["learn"]["condition"] == "service_completed_successfully"


def test_the_image_copies_every_package_the_project_installs():
    include = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]["find"]["include"]
    dockerfile = (DOCKER / "Dockerfile").read_text()
    for package in (p.rstrip("*") for p in include):
        assert f"COPY {package} ./{package}" in dockerfile, package
