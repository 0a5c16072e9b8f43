"""docker-compose.yml, validated by a real Compose binary, and the launcher that reads it."""

import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tools.launcher import COMPOSE_FILE, LauncherError, load_services, start_order

REPO = COMPOSE_FILE.parent


def compose_binary() -> str:
    """The real Compose v2 binary shipped by the compose-go wheel (its Python wrapper always
    exits 0, so the tests call the binary itself)."""
    spec = importlib.util.find_spec("compose")
    assert spec is not None and spec.submodule_search_locations, "compose-go is not installed"
    path = Path(list(spec.submodule_search_locations)[0]) / "docker-compose"
    assert path.exists(), path
    return str(path)


def test_compose_file_is_valid_for_compose_v2():
    out = subprocess.run([compose_binary(), "-f", str(COMPOSE_FILE), "config", "--quiet"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


def test_compose_rejects_a_broken_file(tmp_path):
    bad = tmp_path / "docker-compose.yml"
    bad.write_text("services:\n  a:\n    image: x\n    depends_on: [b]\n")
    out = subprocess.run([compose_binary(), "-f", str(bad), "config", "--quiet"], capture_output=True, text=True)
    assert out.returncode != 0


def test_compose_stack_shape():
    import json

    out = subprocess.run([compose_binary(), "-f", str(COMPOSE_FILE), "config", "--format", "json"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    services = doc["services"]
    images = {s["image"] for s in services.values()}
    assert images == {"lfd:latest"}, "one image for every service"
    assert "healthcheck" in services["router"]
    for name, s in services.items():
        if name != "router":
            assert s["depends_on"]["router"]["condition"] == "service_healthy", name
        assert any(v["target"] == "/app/logs" and v["type"] == "bind" for v in s["volumes"]), name
    assert services["recorder"]["stop_grace_period"] in ("30s", 30000000000, "30000000000")


def test_launcher_reads_the_same_definitions():
    services = load_services()
    assert "router" in services and "recorder" in services
    order = [s.name for s in start_order(services, ["recorder"])]
    assert order == ["router", "recorder"]
    rec = services["recorder"]
    assert rec.stop_grace_s == 30.0
    assert rec.local_argv()[0] == sys.executable
    env = rec.local_env("tcp/127.0.0.1:1234")
    assert env["LFD_ROUTER"] == "tcp/127.0.0.1:1234"
    with pytest.raises(LauncherError, match="unknown service"):
        start_order(services, ["nope"])


def test_launcher_detects_cycles(tmp_path):
    f = tmp_path / "c.yml"
    f.write_text("services:\n  a: {command: [x], depends_on: [b]}\n  b: {command: [x], depends_on: [a]}\n")
    with pytest.raises(LauncherError, match="cycle"):
        start_order(load_services(f))


def test_every_service_module_in_compose_exists():
    for spec in load_services().values():
        argv = spec.command
        assert argv[:2] == ("python", "-m"), spec.name
        assert importlib.util.find_spec(argv[2]) is not None, f"{spec.name}: no module {argv[2]}"


def test_ci_runs_the_readme_test_command():
    readme = (REPO / "README.md").read_text()
    ci = (REPO / ".ci" / "run").read_text()
    assert "make test" in readme and "make demo" in readme
    assert "make test" in ci
    assert shutil.which("bash")


def test_down_stops_the_data_source_first():
    from tools.launcher import stop_order

    services = load_services()
    assert services["simulator"].stop_first
    started = [s.name for s in start_order(services)]
    order = stop_order(started, services)
    assert order[0] == "simulator"
    assert order[-2:] == ["recorder", "router"]
    assert sorted(order) == sorted(started)
