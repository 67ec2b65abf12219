"""compose.yaml's ``vllm`` profile (issue 15): an OpenAI-compatible vLLM server on a GPU with prefix caching,
and a one-shot job that switches both tiers to it once it is healthy. Neither can be pulled or run here (no
image registry, no GPU): this checks the file; scripts/test-containers.sh config runs the compose config check.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

from skylane.schemas import ScenarioConfig, scenarios

ROOT = Path(__file__).resolve().parents[2]
COMPOSE = yaml.safe_load((ROOT / "compose.yaml").read_text())
SVCS = COMPOSE["services"]
_VAR = re.compile(r"\$\{([A-Z0-9_]+)(?::-([^}]*))?\}")


def interpolate(value: str) -> str:
    """Compose's ${VAR:-default} with every variable unset."""
    return _VAR.sub(lambda m: m.group(2) or "", value)


def flags(svc: str) -> dict[str, str]:
    return dict(interpolate(a).removeprefix("--").partition("=")[::2] for a in SVCS[svc]["command"])


def test_vllm_serves_one_model_on_a_gpu_with_prefix_caching():
    v = SVCS["vllm"]
    assert v["profiles"] == ["vllm"] and SVCS["vllm-config"]["profiles"] == ["vllm"]
    tag = interpolate(v["image"]).split(":")[1]
    major, minor = (int(x) for x in tag.removeprefix("v").split(".")[:2])
    assert (major, minor) >= (0, 17), "Qwen 3.5 needs vLLM >= 0.17"
    dev = v["deploy"]["resources"]["reservations"]["devices"][0]
    assert dev["driver"] == "nvidia" and "gpu" in dev["capabilities"]
    f = flags("vllm")
    assert "enable-prefix-caching" in f and f["port"] == "8000" and f["model"].startswith("Qwen/Qwen3.5")
    assert "hf-cache" in COMPOSE["volumes"] and any(m.startswith("hf-cache:") for m in v["volumes"])
    assert "8000/health" in " ".join(v["healthcheck"]["test"])


def test_vllm_config_switches_both_tiers_to_the_served_model():
    job = SVCS["vllm-config"]
    assert job["depends_on"]["vllm"]["condition"] == "service_healthy"
    env = {k: interpolate(str(x)) for k, x in job["environment"].items()}
    assert env["SKYLANE_VLLM_SERVED_NAME"] == flags("vllm")["served-model-name"]
    assert env["SKYLANE_VLLM_CONCURRENCY"] == flags("vllm")["max-num-seqs"], "a tick's requests fit the batch"
    script = job["command"][0].replace("$$", "$")
    fmt = re.search(r"printf '([^']+)'", script).group(1)
    name, conc = env["SKYLANE_VLLM_SERVED_NAME"], env["SKYLANE_VLLM_CONCURRENCY"]
    overrides = json.loads(fmt % (name, conc, name))
    target = re.search(r"> (\S+)$", script.strip()).group(1)
    gw = {k: interpolate(str(x)) for k, x in SVCS["gateway"]["environment"].items()}
    assert target == gw["SKYLANE_GATEWAY_SCENARIO_DEFAULTS_FILE"]
    assert any(m.startswith("llm-config:") for m in job["volumes"])
    from skylane.gateway.api import _merge

    sc = ScenarioConfig.model_validate(_merge(scenarios.load("default").model_dump(mode="json"), overrides))
    for tier in (sc.agents.edge, sc.haps.llm):
        assert tier.backend.value == "openai" and tier.model == name and tier.base_url == "http://vllm:8000/v1"
        assert tier.prompt_version == "v3" and tier.answer_style.value == "compact"
    assert sc.agents.edge.max_concurrency == int(conc)


@pytest.mark.skipif(shutil.which("docker-compose") is None, reason="docker-compose not installed")
def test_compose_config_check_accepts_the_profile():
    r = subprocess.run(
        ["docker-compose", "-p", "skylane", "--profile", "vllm", "config", "-q"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
