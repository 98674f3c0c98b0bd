"""The memory estimate against the measured peak of one planning call, in a fresh process."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
MEASURE = """
import gc, json, resource, sys, threading, time
import torch
import pets
from pets.config import load_config
from pets.memory import planning_bytes
from pets.tasks import get_task
from pets.build import build
from pets.trainer import Trainer

cfg = load_config(sys.argv[1], sys.argv[3:])
task = get_task(cfg.task)
trainer = Trainer(cfg, build(cfg, task), sys.argv[2])
obs, _ = trainer.parts.env.reset(seed=0)
score = trainer.parts.agent.objective(obs)
act_dim = trainer.parts.env.action_space.shape[0]
score(torch.zeros(4, cfg.planner.horizon, act_dim))  # kernels and allocator warmed up
gc.collect()
page = resource.getpagesize()


def resident() -> int:
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * page


# The resident set sampled every millisecond during the call (its tensors live for most of it):
# unlike the process's high-water mark, this does not depend on what start-up once allocated.
before, samples, running = resident(), [], True


def sample() -> None:
    while running:
        samples.append(resident())
        time.sleep(0.001)


sampler = threading.Thread(target=sample)
sampler.start()
score(torch.rand(cfg.planner.population, cfg.planner.horizon, act_dim, generator=torch.Generator().manual_seed(0)))
running = False
sampler.join()
peak = max(samples) - before
obs_dim = trainer.parts.env.observation_space.shape[0]
print(json.dumps({"measured": peak, "estimate": planning_bytes(cfg, obs_dim, act_dim, obs_dim + 2)}))
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="ru_maxrss in kB and /proc are Linux's")
@pytest.mark.parametrize("overrides", [["planner.propagation=ts_inf"], ["planner.propagation=ds"]])
def test_planning_estimate_bounds_the_measured_peak(tmp_path, overrides):
    """The estimate must cover what one planning call really takes, and not by so much that
    it would refuse configs that fit (within 2.5x)."""
    args = [str(ROOT / "configs" / "cartpole.yaml"), str(tmp_path), "video_every=0", "trials=1",
            "planner.population=20000", *overrides]
    done = subprocess.run([sys.executable, "-c", MEASURE, *args], capture_output=True, text=True, timeout=300,
                          env={"OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"}, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["measured"] > 50 * 2**20  # the call is big enough to measure
    assert result["measured"] <= result["estimate"] <= 2.5 * result["measured"], result
