"""Ad hoc (2026-12-20, issue 14): is the sharp cost's gain on the oracle planner tied to its
second width being the success radius (8 cm)? Runs ``benchmarks/oracle_planner.py`` with
``planner.reward=sharp`` after setting the sharp term's width (``pets.tasks.cartpole.SHARP_WIDTH``,
read at every call) to the width given, on the same 20 env seeds as
``docs/data/oracle_planner_sharp_2026-12-20.json``.

    OMP_NUM_THREADS=1 python docs/data/oracle_sharp_width_2026-12-20.py WIDTH_M OUT
"""
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT), str(ROOT / "benchmarks")]
import oracle_planner  # noqa: E402

import pets.tasks.cartpole  # noqa: E402

width, out = float(sys.argv[1]), sys.argv[2]
pets.tasks.cartpole.SHARP_WIDTH = width
sys.argv = ["oracle_planner.py", "--config", str(ROOT / "configs/cartpole_pilco_pets.yaml"), "--steps", "40",
            "--episodes", "20", "--threads", "1", "--variant", "planner.reward=sharp", "--out", out]
oracle_planner.main()
