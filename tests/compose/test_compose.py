"""compose.yaml and the Dockerfiles agree with the launcher, the services' settings and their packages.

This parses the files and checks them against the code that the local launcher (and its tests) run: the
same entry points, settings every service accepts, consistent ports and volumes, the llm profile, the
Compose 1.29 subset, the router override and the build context. Building and running the images for real
is ``make test-containers`` (scripts/test-containers.sh; needs root and Docker, minutes: docs/deploy.md).
"""

from __future__ import annotations

import importlib
import json
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
import yaml

from skylane.bus import BusMode, BusSettings
from skylane.launcher.local import SERVICES, module_of
from skylane.schemas import LlmConfig, ScenarioConfig, scenarios

ROOT = Path(__file__).resolve().parents[2]
COMPOSE = yaml.safe_load((ROOT / "compose.yaml").read_text())
SVCS = COMPOSE["services"]
_VAR = re.compile(r"\$\{([A-Z0-9_]+)(?::-([^}]*))?\}")

SETTINGS = {
    "sim": "skylane.sim.service:SimSettings",
    "channel": "skylane.channel.service:ChannelSettings",
    "uav-agent": "skylane.uav_agent.service:UavAgentSettings",
    "haps-meta": "skylane.haps_meta.service:HapsMetaSettings",
    "memory-store": "skylane.memory_store.service:MemoryStoreSettings",
    "gateway": "skylane.gateway.settings:GatewaySettings",
}
#: Environment every process may read besides its own SKYLANE_<PKG>_ settings.
COMMON_ENV = {"SKYLANE_INSTANCE", "SKYLANE_LOG_LEVEL", "SKYLANE_STOP_TIMEOUT_S", "OLLAMA_HOST"}


def interpolate(value: str) -> str:
    """Compose's ${VAR:-default} with the defaults (the environment of `docker compose up` with nothing set)."""
    return _VAR.sub(lambda m: m.group(2) or "", str(value))


def env_of(svc: str) -> dict[str, str]:
    return {k: interpolate(v) for k, v in (SVCS[svc].get("environment") or {}).items()}


def settings_cls(svc: str):
    mod, name = SETTINGS[svc].split(":")
    return getattr(importlib.import_module(mod), name)


def volume_mounts(svc: str) -> dict[str, str]:
    """container path → named volume."""
    out = {}
    for v in SVCS[svc].get("volumes", []):
        vol, path, *_ = v.split(":")
        out[path] = vol
    return out


def test_every_launcher_service_is_in_compose_with_the_launcher_entry_point():
    assert set(SERVICES) <= set(SVCS), f"compose lacks {set(SERVICES) - set(SVCS)}"
    for svc in SERVICES:
        assert SVCS[svc]["command"] == ["python", "-m", module_of(svc)], svc
    skylane_images = {s for s, d in SVCS.items() if "build" in d}
    assert skylane_images == set(SERVICES), "every built image is a service the launcher runs and tests"


@pytest.mark.parametrize("svc", SERVICES)
def test_dockerfile_installs_the_package_the_launcher_starts(svc):
    text = (ROOT / "services" / svc / "Dockerfile").read_text()
    assert SVCS[svc]["build"] == {"context": ".", "dockerfile": f"services/{svc}/Dockerfile"}
    cmd = re.search(r"^CMD (.+)$", text, re.M)
    assert cmd and json.loads(cmd.group(1)) == ["python", "-m", module_of(svc)]
    install = re.search(r"^RUN pip install --prefix=/install --no-deps --no-build-isolation (.+)$", text, re.M)
    assert install, "no no-deps pip install of the Skylane packages"
    paths = [a for a in shlex.split(install.group(1)) if a.startswith("/src/")]
    assert f"/src/services/{svc}" in paths
    # The installed distributions are exactly the service's own and its skylane dependencies.
    project = tomllib.loads((ROOT / "services" / svc / "pyproject.toml").read_text())["project"]
    assert project["name"] == f"skylane-{svc}"
    deps = {re.split(r"[<>=\[ ]", d)[0] for d in project["dependencies"]}
    local = {
        "skylane-schemas": "/src/schemas",
        "skylane-core": "/src/libs/core",
        "skylane-cognition": "/src/libs/cognition",
    }
    want = {local[d] for d in deps if d.startswith("skylane-")} | {f"/src/services/{svc}"}
    assert set(paths) == want, f"{svc}: installs {sorted(paths)}, pyproject needs {sorted(want)}"
    for p in paths:
        assert f"COPY {p.removeprefix('/src/')} {p}" in text, f"{p} installed but not copied"
    # The third-party dependencies are a layer of their own, before any source is copied: from the same
    # packages' pyproject files alone (docker/deps.py), so that a source change reuses it (docs/deploy.md).
    layer = re.search(r"^RUN python /src/docker/deps.py (.+) >/src/requirements.txt \\$", text, re.M)
    assert layer, "no dependency layer (python /src/docker/deps.py ... >/src/requirements.txt)"
    assert shlex.split(layer.group(1)) == paths, "the dependency layer lists other packages than are installed"
    assert re.search(
        r"^ && pip install --prefix=/deps (\$\{TORCH_PIP_ARGS\} )?-r /src/requirements.txt \\$", text, re.M
    )
    first_source = min(text.index(f"COPY {p.removeprefix('/src/')} {p}\n") for p in paths)
    assert layer.start() < first_source, "the dependency layer must come before the sources are copied"
    copied_before = re.findall(r"^COPY (?!--from)(\S+) (\S+)$", text[: layer.start()], re.M)
    assert set(copied_before) <= {("docker/deps.py", "/src/docker/deps.py"), ("docker/wheels", "/wheels")} | {
        (f"{p.removeprefix('/src/')}/pyproject.toml", f"{p}/pyproject.toml") for p in paths
    }, f"only pyproject files before the dependency layer: {copied_before}"
    assert text.index("COPY --from=build /deps /usr/local") < text.index("COPY --from=build /install /usr/local")
    if any(d.startswith("torch") for d in project["dependencies"]):
        # torch's source is a build argument: PyTorch's CPU index by default, a local wheel directory on request
        assert re.search(r'^ARG TORCH_PIP_ARGS="--extra-index-url https://download.pytorch.org/whl/cpu"$', text, re.M)
        assert "${TORCH_PIP_ARGS}" in text[layer.start() : first_source]
        assert text.index("COPY docker/wheels /wheels") < layer.start()
    # Small and unprivileged: multi-stage on one base image, a build argument that defaults to the slim image,
    # a non-root user at run time.
    assert re.search(r"^ARG BASE_IMAGE=python:3\.11-slim-bookworm$", text, re.M), "base image: a build argument"
    froms = re.findall(r"^FROM (\S+)", text, re.M)
    assert froms == ["${BASE_IMAGE}", "${BASE_IMAGE}"], froms
    assert re.search(r"^USER skylane$", text, re.M) and "--uid 10001" in text
    # Directories the compose volumes mount exist and belong to that user (named volumes copy ownership).
    for path in volume_mounts(svc):
        assert path in text and "chown skylane:skylane" in text, f"{svc}: {path} not prepared in the image"


@pytest.mark.parametrize("svc", SERVICES)
def test_environment_is_what_the_settings_accept(svc, monkeypatch):
    env = env_of(svc)
    cls = settings_cls(svc)
    prefix = cls.model_config["env_prefix"]
    for key in env:
        if key.startswith("SKYLANE_BUS_") or key in COMMON_ENV:
            continue
        assert key.startswith(prefix), f"{svc}: {key} is not one of its settings (prefix {prefix})"
        field = key.removeprefix(prefix).lower()
        assert field in cls.model_fields, f"{svc}: {key} names no field of {cls.__name__}"
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    settings = cls()  # refuses nonsense values with a message naming the field
    bus = BusSettings()
    assert bus.mode is BusMode.client and bus.connect == ["tcp/zenohd:7447"], f"{svc} must be a client of zenohd"
    assert settings.bus.mode is BusMode.client
    assert "healthcheck" in SVCS[svc], f"{svc} has no healthcheck"
    assert SVCS[svc]["depends_on"]["zenohd"]["condition"] == "service_healthy"


def test_router_is_zenohd_without_multicast_and_listens_where_clients_connect():
    z = SVCS["zenohd"]
    assert z["image"].startswith("eclipse/zenoh:")
    assert "--no-multicast-scouting" in z["command"]
    assert z["command"][z["command"].index("-l") + 1] == "tcp/0.0.0.0:7447"
    assert "healthcheck" in z


def test_gateway_ports_volumes_and_limits_agree(monkeypatch):
    for k, v in env_of("gateway").items():
        monkeypatch.setenv(k, v)
    from skylane.gateway.settings import GatewaySettings

    gw = GatewaySettings()
    assert gw.host == "0.0.0.0" and gw.auth_token is None  # empty token in compose: generated at start
    published = {}
    for p in SVCS["gateway"]["ports"]:
        host_ip, host_port, container_port = interpolate(p).rsplit(":", 2)
        assert host_ip == "127.0.0.1", "published on loopback unless SKYLANE_BIND says otherwise"
        published[container_port] = host_port
    assert published[str(gw.port)] == str(gw.port)
    assert published[str(gw.rerun_web_port)] == str(gw.rerun_web_port)
    grpc = f"{gw.rerun_grpc_port}-{gw.rerun_grpc_port + gw.max_concurrent_episodes - 1}"
    assert published[grpc] == grpc, "one published live-view port per concurrent episode"
    # The sim writes where the gateway reads, on one shared volume.
    sim = env_of("sim")
    assert sim["SKYLANE_SIM_RUNS_DIR"] == str(gw.runs_dir)
    assert volume_mounts("gateway")[str(gw.runs_dir)] == volume_mounts("sim")[str(gw.runs_dir)] == "runs"
    assert gw.registry_path.parent == gw.runs_dir, "the registry survives restarts on the volume"
    assert int(sim["SKYLANE_SIM_MAX_CONCURRENT_EPISODES"]) >= gw.max_concurrent_episodes
    mem = env_of("memory-store")["SKYLANE_MEMORY_STORE_DB_PATH"]
    assert volume_mounts("memory-store")[str(Path(mem).parent)] == "memory"
    for vol in ("runs", "memory", "ollama", "llm-config"):
        assert vol in COMPOSE["volumes"]


def test_uav_agent_scales():
    a = SVCS["uav-agent"]
    assert "container_name" not in a and "ports" not in a, "a scaled service cannot pin a name or host port"
    assert "replicas" in a["deploy"]


def test_llm_profile_pulls_the_configured_models_and_switches_both_tiers():
    ollama, pull = SVCS["ollama"], SVCS["ollama-pull"]
    assert ollama["profiles"] == ["llm"] and pull["profiles"] == ["llm"]
    assert all("profiles" not in SVCS[s] for s in SERVICES), "without the profile the stack runs on rule backends"
    dev = ollama["deploy"]["resources"]["reservations"]["devices"][0]
    assert dev["driver"] == "nvidia" and "gpu" in dev["capabilities"]
    assert pull["depends_on"]["ollama"]["condition"] == "service_healthy"
    env = env_of("ollama-pull")
    assert env["SKYLANE_EDGE_MODEL"] == LlmConfig().model, "edge model = the contract's default"
    from skylane.schemas import HapsConfig

    assert env["SKYLANE_HAPS_MODEL"] == HapsConfig().llm.model, "HAPS model = the contract's default"
    script = pull["command"][0].replace("$$", "$")
    assert 'ollama pull "$SKYLANE_EDGE_MODEL"' in script and 'ollama pull "$SKYLANE_HAPS_MODEL"' in script
    # Run the printf the job runs and check the file it writes is what the gateway expects.
    fmt = re.search(r"printf '([^']+)'", script).group(1)
    overrides = json.loads(fmt % (env["SKYLANE_EDGE_MODEL"], env["SKYLANE_HAPS_MODEL"]))
    target = re.search(r"> (\S+)$", script.strip()).group(1)
    assert target == env_of("gateway")["SKYLANE_GATEWAY_SCENARIO_DEFAULTS_FILE"]
    assert volume_mounts("ollama-pull")[str(Path(target).parent)] == volume_mounts("gateway")[str(Path(target).parent)]
    from skylane.gateway.api import _merge

    sc = ScenarioConfig.model_validate(_merge(scenarios.load("default").model_dump(mode="json"), overrides))
    assert sc.agents.edge.backend.value == "ollama" and sc.haps.llm.backend.value == "ollama"
    assert sc.agents.edge.model == env["SKYLANE_EDGE_MODEL"] and sc.haps.llm.model == env["SKYLANE_HAPS_MODEL"]
    for svc in ("uav-agent", "haps-meta"):
        assert env_of(svc)["OLLAMA_HOST"] == "http://ollama:11434"


def test_compose_file_is_valid_for_compose_1_29_too():
    """Debian's docker-compose 1.29 refuses a top-level ``name`` ('does not match any of the regexes')."""
    assert "name" not in COMPOSE and "version" not in COMPOSE


def test_python_router_override_replaces_only_the_router():
    over = yaml.safe_load((ROOT / "compose.pyrouter.yaml").read_text())
    assert set(over) == {"services"} and set(over["services"]) == {"zenohd"}
    z = over["services"]["zenohd"]
    assert z["command"][:3] == ["python", "-m", "skylane.bus.router"]
    zenohd = SVCS["zenohd"]["command"]
    assert z["command"][z["command"].index("--listen") + 1] == zenohd[zenohd.index("-l") + 1], "where clients connect"
    assert z["image"] in {SVCS[s]["image"] for s in SERVICES}, "a Skylane image the stack builds anyway"
    assert "7447" in " ".join(z["healthcheck"]["test"])
    from skylane.bus import router

    assert callable(router.main)


def test_edge_override_meshes_the_routers_of_two_hosts():
    """compose.edge.yaml (the edge/cloud split): only the router changes; it is the project's router, listening
    where the clients connect, dialling the central router named by SKYLANE_CENTRAL_ROUTER (none when unset, on
    the central host) and published for the other host's router. tests/mesh runs this very command."""
    over = yaml.safe_load((ROOT / "compose.edge.yaml").read_text())
    assert set(over) == {"services"} and set(over["services"]) == {"zenohd"}
    z = over["services"]["zenohd"]
    assert z["command"][:3] == ["python", "-m", "skylane.bus.router"]
    zenohd = SVCS["zenohd"]["command"]
    assert z["command"][z["command"].index("--listen") + 1] == zenohd[zenohd.index("-l") + 1]
    from skylane.bus import router

    assert set(z["environment"]) == {router.CONNECT_ENV}
    assert z["environment"][router.CONNECT_ENV] == "${SKYLANE_CENTRAL_ROUTER:-}"
    assert [interpolate(p).rsplit(":", 1)[-1] for p in z["ports"]] == ["7447"]
    assert z["image"] in {SVCS[s]["image"] for s in SERVICES}


def test_dockerignore_keeps_the_context_to_what_the_dockerfiles_copy():
    lines = [ln.strip() for ln in (ROOT / ".dockerignore").read_text().splitlines() if ln.strip() and ln[0] != "#"]
    assert lines[0] == "*", "everything excluded first (.venv, runs/, results/, .git)"
    allowed = {ln[1:].rstrip("/") for ln in lines if ln.startswith("!")}
    for dockerfile in (ROOT / "services").glob("*/Dockerfile"):
        for src in re.findall(r"^COPY (?!--from)(\S+) ", dockerfile.read_text(), re.M):
            assert any(src == a or src.startswith(a + "/") for a in allowed), f"{dockerfile}: {src} not in the context"


def test_dependency_layer_lists_exactly_the_third_party_requirements(tmp_path):
    """docker/deps.py (the Dockerfiles' dependency layer): every non-Skylane requirement of the given packages,
    once; the build backend with --build; a missing pyproject.toml is a clear error, not a traceback."""
    dirs = [ROOT / d for d in ("schemas", "libs/core", "libs/cognition", "services/uav-agent")]
    out = subprocess.run([sys.executable, ROOT / "docker/deps.py", *dirs], capture_output=True, text=True, check=True)
    reqs = out.stdout.split()
    want = []
    for d in dirs:
        for r in tomllib.loads((d / "pyproject.toml").read_text())["project"]["dependencies"]:
            if not r.startswith("skylane-") and r not in want:
                want.append(r)
    assert reqs == want and "torch==2.13.0" in reqs and not any(r.startswith("skylane") for r in reqs)
    build = subprocess.run([sys.executable, ROOT / "docker/deps.py", "--build", *dirs], capture_output=True, text=True)
    assert build.stdout.split() == ["hatchling>=1.25"]
    bad = subprocess.run([sys.executable, ROOT / "docker/deps.py", tmp_path], capture_output=True, text=True)
    assert bad.returncode == 2 and f"no {tmp_path}/pyproject.toml" in bad.stderr and "Traceback" not in bad.stderr


@pytest.mark.parametrize("svc", SERVICES)
def test_numba_kernels_are_cached_for_the_user_that_runs_the_service(svc):
    """numba keeps a cache only where it may write: a warm-up as root (into the package directory) is ignored
    at run time, and the uav-agent's decoder then compiled past the sim's assignment deadline. Every image
    whose service depends on numba loads its kernels after ``USER skylane`` (docker/warm_up.py)."""
    text = (ROOT / "services" / svc / "Dockerfile").read_text()
    project = tomllib.loads((ROOT / "services" / svc / "pyproject.toml").read_text())["project"]
    run = f"RUN python /tmp/warm_up.py {svc}\n"
    if not any(re.split(r"[<>=\[ ]", d)[0] == "numba" for d in project["dependencies"]):
        assert run not in text
        return
    assert run in text and "COPY docker/warm_up.py /tmp/warm_up.py\n" in text
    assert text.index(run) > text.index("USER skylane\n"), "warmed up as root: numba would not use that cache"
    warm = subprocess.run([sys.executable, ROOT / "docker/warm_up.py", "nothing"], capture_output=True, text=True)
    assert warm.returncode == 2 and svc in warm.stderr


@pytest.mark.parametrize("svc", SERVICES)
def test_images_carry_the_commit_in_their_last_layer(svc):
    """An image has no .git: its outputs carry the commit only through SKYLANE_GIT_COMMIT (skylane.runtime.version),
    a build argument that scripts/test-containers.sh passes. Set after every RUN, so a new commit rebuilds only the
    ENV layer, never the dependencies or the numba warm-up."""
    text = (ROOT / "services" / svc / "Dockerfile").read_text()
    final = text[text.rindex("\nFROM ") :]
    env = re.search(
        r"^ENV .*SKYLANE_GIT_COMMIT=\$\{SKYLANE_GIT_COMMIT\} SKYLANE_GIT_DIRTY=\$\{SKYLANE_GIT_DIRTY\}$", final, re.M
    )
    assert env and "ARG SKYLANE_GIT_COMMIT=\n" in final and "ARG SKYLANE_GIT_DIRTY=\n" in final
    assert all(m.start() < env.start() for m in re.finditer(r"^(RUN|COPY) ", final, re.M))
    script = (ROOT / "scripts/test-containers.sh").read_text()
    assert '--build-arg "SKYLANE_GIT_COMMIT=$commit"' in script and '--build-arg "SKYLANE_GIT_DIRTY=$dirty"' in script
