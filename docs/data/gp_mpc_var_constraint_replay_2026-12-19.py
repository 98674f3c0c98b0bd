"""Replay one GP-MPC trial (recorded observations and actions) and, at each step, the plan the
agent of ``VARIANT`` makes there: its smallest chance-constraint margin over the horizon (m; 0 =
active; the GP-MPC-Var margin, delta from the run's config, whatever ``VARIANT`` plans) and the
horizon step where it is, beside the observed tip distance.

    python docs/data/gp_mpc_var_constraint_replay_2026-12-19.py RUN_DIR TRIAL VARIANT OUT_JSON

Run on 2026-12-19 from a worktree at b0f698b (the pets code of main then)."""
import json
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
from first_success import read_rows  # noqa: E402

from pets.buffer import ReplayBuffer  # noqa: E402
from pets.build import build  # noqa: E402
from pets.config import load_config  # noqa: E402
from pets.control.gp_mpc import GPMPCAgent, plan_terms  # noqa: E402
from pets.envs.cartpole_pilco import tip_distance  # noqa: E402
from pets.models.base import Transitions  # noqa: E402
from pets.tasks import get_task  # noqa: E402

run, trial, variant = Path(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
cfg = load_config(run / "config.yaml", ["tensorboard=false", "video_every=0", "threads=1"])
rows = read_rows(run)
before = int(sum(r["eval/steps"] for r in rows if r["trial"] < trial))
steps = int([r for r in rows if r["trial"] == trial][0]["eval/steps"])
data = ReplayBuffer.load(run / "buffer.npz").transitions()
task = get_task(cfg.task)
parts = build(cfg, task, render=False)
torch.set_num_threads(1)
parts.model.fit(Transitions(*(f[:before] for f in data)), parts.fit_rng)
acfg = load_config(run / "config.yaml", ["threads=1", f"gp_mpc.variant={variant}"]).gp_mpc
space = parts.env.action_space
agent = GPMPCAgent(parts.model, task, acfg, space.low, space.high, seed=cfg.seed)
agent.update(None)
window = slice(before, before + steps)
obs_all, act_all, next_all = data.obs[window], data.action[window], data.next_obs[window]
out = []
for t in range(steps):
    obs = np.asarray(obs_all[t], dtype=np.float64)
    a = agent.act(obs)
    agent.previous = (obs, np.asarray(act_all[t], dtype=np.float64))  # the recorded action enters the GP
    plan = torch.as_tensor(np.concatenate([a[None], agent.plan[:-1]]), dtype=torch.float64)
    total, margins = plan_terms(torch.as_tensor(obs), plan, agent.gp, task, "var", acfg.delta)
    m = margins.numpy()
    tip = float(tip_distance(obs))
    out.append({"t": t, "tip_obs": tip, "cost": float(total), "min_margin": float(m.min()), "argmin": int(m.argmin()),
                "action": float(a[0]), "recorded": float(act_all[t][0]), "x": float(obs[0])})
    print(f"{t:2d} tip {tip:.2f} x {obs[0]:+.2f} a {a[0]:+6.2f} rec {act_all[t][0]:+6.2f} cost {float(total):6.2f} "
          f"min margin {m.min():+.3f} at h {m.argmin()}", flush=True)
Path(sys.argv[4]).write_text(json.dumps(out, indent=1))
