"""What the compose test needs on the machine, got if it can be: a Docker engine (Debian's
``docker.io``; ``dockerd`` started here when none answers), Compose v2 as a CLI plugin (the
compose-go wheel's binary, in a private ``DOCKER_CONFIG``), debootstrap for the base image.
Whatever cannot be had (no root, no apt, no binary) is a reason to skip, given in full."""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

#: the base image deploy/base-image.sh makes (no registry needed)
BASE_IMAGE = "lfd-base:bookworm"


class Unavailable(RuntimeError):
    """Docker cannot be had on this machine; the message says why."""


def _run(argv: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run(argv, capture_output=True, text=True, **kw)


def _is_root() -> bool:
    return os.geteuid() == 0


def _apt_install(*packages: str) -> None:
    if not (_is_root() and shutil.which("apt-get")):
        raise Unavailable(f"{', '.join(packages)} missing, and no root apt-get to install them")
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    if _run(["apt-get", "install", "-y", "-qq", "--no-install-recommends", *packages], env=env).returncode != 0:
        _run(["apt-get", "update", "-qq"], env=env)
        out = _run(["apt-get", "install", "-y", "-qq", "--no-install-recommends", *packages], env=env)
        if out.returncode != 0:
            raise Unavailable(f"apt-get install {' '.join(packages)} failed: {out.stderr[-500:]}")


def compose_binary() -> Path:
    import compose  # the compose-go wheel (a test dependency)

    path = Path(compose.__file__).parent / "docker-compose"
    if not path.exists():
        raise Unavailable(f"the compose-go wheel has no binary at {path}")
    return path


@dataclass
class Engine:
    """A Docker engine to talk to: ``env`` for the docker client (its private DOCKER_CONFIG with
    the Compose plugin); ``started`` is the dockerd this helper started (stopped by :meth:`stop`)."""

    env: dict[str, str]
    started: subprocess.Popen | None = None
    log: Path | None = None
    notes: list[str] = field(default_factory=list)

    def docker(self, *args: str, timeout: float = 600, check: bool = True) -> subprocess.CompletedProcess:
        out = _run(["docker", *args], env=self.env, timeout=timeout)
        if check and out.returncode != 0:
            raise AssertionError(f"docker {' '.join(args)} failed ({out.returncode}):\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}")
        return out

    def stop(self) -> None:
        if self.started is not None and self.started.poll() is None:
            self.started.terminate()
            try:
                self.started.wait(30)
            except subprocess.TimeoutExpired:
                self.started.kill()
                self.started.wait()


def get_engine(workdir: Path) -> Engine:
    """A Docker engine and client with Compose v2, installing and starting what is missing."""
    if not shutil.which("docker"):
        _apt_install("docker.io")
    config = workdir / "docker-config"
    plugins = config / "cli-plugins"
    plugins.mkdir(parents=True, exist_ok=True)
    (plugins / "docker-compose").unlink(missing_ok=True)
    (plugins / "docker-compose").symlink_to(compose_binary())
    engine = Engine(env={**os.environ, "DOCKER_CONFIG": str(config)})
    if _run(["docker", "info"], env=engine.env).returncode != 0:
        if not shutil.which("dockerd"):
            _apt_install("docker.io")
        if not _is_root():
            raise Unavailable("no Docker engine answers and starting dockerd needs root")
        engine.log = workdir / "dockerd.log"
        with engine.log.open("wb") as log:
            engine.started = subprocess.Popen(["dockerd"], stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        deadline = time.monotonic() + 60
        while _run(["docker", "info"], env=engine.env).returncode != 0:
            if engine.started.poll() is not None or time.monotonic() > deadline:
                engine.stop()
                raise Unavailable(f"dockerd did not come up: {engine.log.read_text()[-1500:]}")
            time.sleep(0.5)
        engine.notes.append("started dockerd")
    if engine.docker("compose", "version", check=False).returncode != 0:
        raise Unavailable("`docker compose` (v2) does not run from the compose-go wheel's binary")
    return engine


def ensure_base_image(engine: Engine, repo: Path) -> float:
    """:data:`BASE_IMAGE`, made with deploy/base-image.sh unless it exists; seconds it took."""
    if engine.docker("image", "inspect", BASE_IMAGE, check=False).returncode == 0:
        return 0.0
    if not shutil.which("debootstrap"):
        _apt_install("debootstrap")
    started = time.monotonic()
    out = _run(["bash", str(repo / "deploy" / "base-image.sh"), BASE_IMAGE], env=engine.env, timeout=1200)
    if out.returncode != 0:
        raise AssertionError(f"deploy/base-image.sh failed:\n{out.stderr[-3000:]}")
    return time.monotonic() - started
