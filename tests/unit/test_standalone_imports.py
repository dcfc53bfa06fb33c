"""The learner stands alone: importing it (or any learner-side module) loads no HTTP client."""

import json
import subprocess
import sys

import pytest

LEARNER_MODULES = [
    "actionpriors.learner",
    "actionpriors.fastloop",
    "actionpriors.prior_use",
    "actionpriors.schedules",
    "actionpriors.recording",
    "actionpriors.reachability",
    "actionpriors.envs",
    "actionpriors.adapters.toy_text",
]


@pytest.mark.parametrize("module", LEARNER_MODULES)
def test_a_learner_module_imports_without_httpx_or_the_client(module: str) -> None:
    loaded = "sorted(m for m in sys.modules if m == 'httpx' or m.startswith('actionpriors.client'))"
    code = f"import json, sys, {module}; print(json.dumps({loaded}))"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(done.stdout) == [], f"{module} imports the HTTP client"
