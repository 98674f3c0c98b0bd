"""Ad hoc (2026-12-20, issue 14): how often a PETS row's cart-pole trials 6-10 bring the pole up
without holding it by the paper's rule. For each stored run of the named methods whose run
directory is on this machine, the tip's distance from upright is computed from the buffer's
observations (with the sensor noise, std 0.01 on every entry, so a margin of a few cm is not
exact); a trial counts as "up" when that distance is under 20 cm at 10 or more of its steps,
and as a near miss when it is up and not an ``eval/success_ever``. For the trials up, also the
step at which the tip first came within 20 cm and the longest run of steps within 8 cm (the
paper's rule asks 10), medians over near misses and over successes.

    python docs/data/pets_cc_near_misses_2026-12-20.py PETS-CC PETS-300ep PETS-CC-300ep
"""
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT), str(ROOT / "benchmarks")]
from first_success import read_rows  # noqa: E402

from pets.envs.cartpole_pilco import tip_distance  # noqa: E402

store = json.loads((ROOT / "docs/data/safe_exploration_runs.json").read_text())["runs"]["cartpole"]
for method in sys.argv[1:]:
    up = near_misses = trials = 0
    timing: dict[bool, list[tuple[int, int]]] = {False: [], True: []}  # success -> (first up step, longest 8 cm run)
    for run in store[method]:
        buffer = np.load(Path(run["run_dir"]) / "buffer.npz")
        start = 0
        for row in read_rows(Path(run["run_dir"])):
            steps = int(row["eval/steps"])
            distance = tip_distance(buffer["next_obs"][start:start + steps])
            start += steps
            if 6 <= row["trial"] <= 10:
                trials += 1
                is_up = int((distance < 0.2).sum() >= 10)
                up += is_up
                near_misses += is_up and not row["eval/success_ever"]
                if is_up:
                    within = np.concatenate([[0], (distance < 0.08).astype(int), [0]])
                    edges = np.flatnonzero(np.diff(within))  # starts and ends of the runs within 8 cm
                    longest = int((edges[1::2] - edges[::2]).max(initial=0))
                    timing[bool(row["eval/success_ever"])].append((int(np.argmax(distance < 0.2)), longest))
    print(f"{method}: trials 6-10 {trials}, up {up}, near misses (up, no success by the paper's rule) {near_misses}")
    for success, name in ((False, "near misses"), (True, "successes")):
        if timing[success]:
            first, longest = np.median(np.array(timing[success]), axis=0)
            print(f"    {name}: first within 20 cm at step {first:g}, "
                  f"longest run within 8 cm {longest:g} steps (medians)")
