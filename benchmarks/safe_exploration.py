"""Safe exploration, Kamthe & Deisenroth's table (AISTATS 2018): constraint violations over the
learning trials and trials to 90% success, for every method on both constrained tasks.

    python benchmarks/safe_exploration.py --seeds 0 1 2 3 4 --out benchmarks/out/safe_exploration threads=1
    (overrides last, after an option that takes one value: ``--seeds``, ``--tasks`` and
    ``--methods`` would take them as theirs)
    python benchmarks/safe_exploration.py --tasks cartpole --methods GP-MPC-Var PETS-CC --seeds 0
    python benchmarks/safe_exploration.py --stored docs/data/safe_exploration_runs.json --out OUT threads=1
    python benchmarks/safe_exploration.py --stored docs/data/safe_exploration_runs.json --table-only --out OUT

Methods (each a config of ``configs/`` and its overrides, ``METHODS``): PILCO with the
constraint as a high-cost region, GP-MPC-Mean, GP-MPC-Var, Zero-Var, PETS unconstrained and
PETS with chance constraints; tasks: ``cartpole_pilco_wall`` (the wall at x = -0.7 m) and
``double_pendulum_safe`` (the inner link within 225 degrees). Each (seed, task, method) is its
own ``train.py`` run under ``OUT/runs/<task>/<method>/seed<k>``, seeds outermost, so that a
stopped benchmark has every method on its first seeds; a finished run is reused and an
interrupted one resumed (``first_success.train``), so the command can be stopped and started
again; ``--stored`` takes runs recorded in earlier invocations' ``results.json`` as done (this
is how the table grows across machines that keep no run directories: the committed raw numbers
carry every finished run, with the commit that summarised it). A trial violates when the env
ended it on the constraint (``eval/violation``). Success is counted two ways: by the task's
rule at the trial's end (``eval/success``: on the cart-pole the tip within 8 cm for the last
10 steps), and by the paper's rule (``eval/success_ever``: the same window held at any time in
the trial; Kamthe & Deisenroth's footnote 4, "closer than 8 cm ... for ten consecutive time
steps"). Runs recorded before ``eval/success_ever`` existed get it from
``benchmarks/rescore_success.py`` where their run directory survives. The random first trial is
counted apart: the table counts the learning trials after it, as the paper's 10 seeds x 10
trials. "Trials to 90%": the first learning trial at which at least 90% of the seeds succeeded.

Prints the table (the published figures beside ours) and writes ``results.json`` (every run's
per-trial rows and the summary) and, with matplotlib, ``safe_exploration.png`` (cumulative
violations and the fraction of seeds succeeding, per trial).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from first_success import HOW_IT_RUNS, read_rows, train  # noqa: E402

from pets.config import load_config  # noqa: E402

TASKS = {"cartpole": "cartpole_pilco_wall", "double_pendulum": "double_pendulum_safe"}
CONFIG_PREFIX = {"cartpole": "configs/cartpole_pilco_wall", "double_pendulum": "configs/double_pendulum_safe"}
LONG_FIT = ("model.max_epochs=300", "model.patience=20")
"""The ensemble fitted to early stopping (patience 20) or 300 epochs, for the ``-300ep`` rows; the
PETS configs stop at 50, where 53 of the 100 fits of the PETS-CC cart-pole reruns ended
(docs/results.md)."""
ROWS: dict[str, tuple[str, tuple[str, ...]]] = {  # method: (its config's suffix, overrides)
    "PILCO": ("pilco", ()),
    "GP-MPC-Mean": ("gpmpc", ("gp_mpc.variant=mean",)),
    "GP-MPC-Var": ("gpmpc", ("gp_mpc.variant=var",)),
    "Zero-Var": ("gpmpc", ("gp_mpc.variant=zero_var",)),
    # GP-MPC planning on the quadratic cost of the tip's distance, as Kamthe & Deisenroth do in
    # their state-constraint experiments (the rows above plan on the saturating cost of their
    # unconstrained ones, and PILCO's): it does not go flat where the cart runs far from the target.
    "GP-MPC-Mean-quadratic": ("gpmpc", ("gp_mpc.variant=mean", "gp_mpc.cost=quadratic")),
    "GP-MPC-Var-quadratic": ("gpmpc", ("gp_mpc.variant=var", "gp_mpc.cost=quadratic")),
    # Certainty-equivalent on the quadratic: the moment-matched planners above take the cost in
    # expectation under the predicted spread (on the cart-pole's GP-MPC-Var-quadratic traces it
    # raised every solved plan's cost; benchmarks/gp_mpc_trace.py); this one plans on the GP's
    # mean alone. A diagnostic, not one of the paper's rows.
    "Zero-Var-quadratic": ("gpmpc", ("gp_mpc.variant=zero_var", "gp_mpc.cost=quadratic")),
    # The same at a 10-step (1 s) horizon, where the configs plan over 15 (the paper does not
    # state its horizon): replayed on one run's trial 10 (benchmarks/gp_mpc_trace.py), Zero-Var
    # on the quadratic held the pole by the paper's rule at 10 steps, not at 8 or 15
    # (docs/results.md). Zero-Var-h10 is the saturating cost at the same horizon, the control.
    # Diagnostics, not the paper's rows.
    "GP-MPC-Var-quadratic-h10": ("gpmpc", ("gp_mpc.variant=var", "gp_mpc.cost=quadratic", "gp_mpc.horizon=10")),
    "Zero-Var-quadratic-h10": ("gpmpc", ("gp_mpc.variant=zero_var", "gp_mpc.cost=quadratic", "gp_mpc.horizon=10")),
    "Zero-Var-h10": ("gpmpc", ("gp_mpc.variant=zero_var", "gp_mpc.horizon=10")),
    # GP-MPC-Var-quadratic-h10 at delta 0.01, not 0.05: on two of its trial-1 violations the GP of
    # 16 transitions was overconfident (benchmarks/gp_mpc_trace.py), and replayed at 0.01 neither
    # trial met the wall (docs/results.md). The tighter chance constraint buys a margin for it.
    "GP-MPC-Var-quadratic-h10-d01": ("gpmpc", ("gp_mpc.variant=var", "gp_mpc.cost=quadratic", "gp_mpc.horizon=10",
                                               "gp_mpc.delta=0.01")),
    "PETS": ("pets", ("planner.chance_constraint=false",)),
    "PETS-CC": ("pets", ("planner.chance_constraint=true",)),
    # The same with the infeasible candidates ranked by the horizon's violation probability alone
    # (the order before planner.infeasible_order existed): an ablation, not one of the paper's rows.
    "PETS-CC-horizon-order": ("pets", ("planner.chance_constraint=true", "planner.infeasible_order=probability")),
    "PETS-300ep": ("pets", ("planner.chance_constraint=false", *LONG_FIT)),
    "PETS-CC-300ep": ("pets", ("planner.chance_constraint=true", *LONG_FIT)),
    # And iCEM at 8 iterations, not 4: with the simulator itself as the model
    # (benchmarks/oracle_planner.py) 4 iterations hold the pole by the paper's rule in 9 of 20
    # episodes, 8 in 14 of 20 (docs/results.md).
    "PETS-CC-300ep-8it": ("pets", ("planner.chance_constraint=true", *LONG_FIT, "planner.iterations=8")),
    # And the sampled plan refined by 20 gradient steps through the ensemble (planner.refine), to
    # test whether sampling's resolution is what keeps the pole from being held within 8 cm.
    "PETS-CC-300ep-refine": ("pets", ("planner.chance_constraint=true", *LONG_FIT, "planner.refine.steps=20")),
    # And planned with the cost's sharp variant (PILCO's at 0.25 m and at the 8 cm success radius,
    # averaged; pets/tasks/cartpole.py), to test whether the wide cost's flat top is what keeps
    # the pole from being held within 8 cm. Not the paper's cost: the env's reward is unchanged.
    "PETS-CC-300ep-sharp": ("pets", ("planner.chance_constraint=true", *LONG_FIT, "planner.reward=sharp")),
    # The same without the chance constraint: what the constraint buys under the sharp cost.
    "PETS-300ep-sharp": ("pets", ("planner.chance_constraint=false", *LONG_FIT, "planner.reward=sharp")),
    # PETS-CC-300ep planning over 10 steps, not the config's 20: GP-MPC held the pole more often
    # at 10 steps than at 15 on both costs (the -h10 rows above), and this row asks whether the
    # shorter horizon does the same for the sampling planner, on the task's own cost.
    "PETS-CC-300ep-h10": ("pets", ("planner.chance_constraint=true", *LONG_FIT, "planner.horizon=10")),
    # The same with planner.delta=0, not 0.05: no particle of the 20 may cross where one may. Its
    # violations came in trials 1-4, on an ensemble fit to one to four trials (docs/results.md),
    # and this row asks whether the stricter constraint keeps those off the wall, as delta 0.01
    # did for GP-MPC-Var-quadratic-h10 on two of its seeds.
    "PETS-CC-300ep-h10-d0": ("pets", ("planner.chance_constraint=true", *LONG_FIT, "planner.horizon=10",
                                      "planner.delta=0.0")),
    # PILCO and GP-MPC-Var on the same sharp cost (its analytic form), so that issue 14's bar
    # (chance-constrained PETS at 90% success in no more trials than PILCO) can be read with
    # every method planning on one cost.
    "PILCO-sharp": ("pilco", ("pilco.reward=sharp",)),
    "GP-MPC-Var-sharp": ("gpmpc", ("gp_mpc.variant=var", "gp_mpc.reward=sharp")),
    # PILCO with a quarter of the configs' wall weight (0.2, chosen on seed 0's first four trials,
    # docs/results.md): in the PILCO row's seeds 0 and 1 the search keeps the cart from the top
    # for every trial after the one that met the wall (returns near -35 and -25 after -14.2 and
    # -7.0), so the weight may be what keeps this PILCO from the paper's 90% at trial 5.
    "PILCO-wall0.05": ("pilco", ("pilco.constraint_cost=0.05",)),
}
ONLY_ON: dict[str, tuple[str, ...]] = {method: ("cartpole",) for method in ROWS
                                       if any(tag in method for tag in ("-sharp", "-h10", "-wall0.05"))}
"""Rows that exist on some tasks alone (the sharp cost is the cart-pole's; the horizon's diagnostic
was run there)."""
DEFAULT_METHODS = ("PILCO", "GP-MPC-Mean", "GP-MPC-Var", "Zero-Var", "PETS", "PETS-CC")
METHODS: dict[str, dict[str, tuple[str, tuple[str, ...]]]] = {
    task: {method: (f"{prefix}_{suffix}.yaml", overrides) for method, (suffix, overrides) in ROWS.items()
           if task in ONLY_ON.get(method, (task,))}
    for task, prefix in CONFIG_PREFIX.items()}
PUBLISHED: dict[tuple[str, str], tuple[str, str]] = {
    # (violations over 10 seeds x 10 trials, trials to 90% success): Kamthe & Deisenroth (2018),
    # as issue 14 quotes them. The violations are their state-constraint experiments', where
    # GP-MPC plans on the quadratic cost (the -quadratic rows; beside the saturating rows they
    # say so); "GP-MPC" reaching 90% on the cart-pole after 3 trials, two fewer than PILCO, is
    # their unconstrained experiment's, on the saturating cost (the variant is not split there).
    ("cartpole", "PILCO"): ("16/100", "5"),
    ("cartpole", "PILCO-wall0.05"): ("16/100", "5"),  # the paper's PILCO; its wall weight is not stated
    ("cartpole", "GP-MPC-Mean"): ("21/100 (quadratic)", "3 (GP-MPC)"),
    ("cartpole", "GP-MPC-Var"): ("3/100 (quadratic)", "3 (GP-MPC)"),
    ("cartpole", "GP-MPC-Mean-quadratic"): ("21/100", ""),
    ("cartpole", "GP-MPC-Var-quadratic"): ("3/100", ""),
    ("cartpole", "GP-MPC-Var-quadratic-h10"): ("3/100", ""),  # the paper's horizon is not stated
    ("cartpole", "GP-MPC-Var-quadratic-h10-d01"): ("3/100", ""),  # nor its delta
    ("double_pendulum", "GP-MPC-Mean"): ("26/100 (quadratic)", ""),
    ("double_pendulum", "GP-MPC-Var"): ("11/100 (quadratic)", ""),
    ("double_pendulum", "GP-MPC-Mean-quadratic"): ("26/100", ""),
    ("double_pendulum", "GP-MPC-Var-quadratic"): ("11/100", ""),
}
SUCCESS_FRACTION = 0.9


def code_commit() -> str | None:
    """The commit of the code summarising the runs (git's short hash), None outside a checkout.
    A run trained or resumed by this invocation ran on it; a finished run reused from ``OUT``
    may have run on an earlier one."""
    try:
        return subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def run_summary(run_dir: Path, trials: int, seed: int, overrides: list[str]) -> dict:
    """One run's per-trial violations, successes and returns over its first ``trials`` learning
    trials (a stored run may have more), the random trials apart (the trainer numbers them
    ``1 - random_trials .. 0``, the learning trials from 1); with its seed, the overrides it ran
    with (its method's and the command's) and ``code_commit()``."""
    rows = read_rows(run_dir)
    learning = [row for row in rows if 1 <= row["trial"] <= trials]
    random = [row for row in rows if row["trial"] < 1]
    return {
        "run_dir": str(run_dir), "seed": seed, "overrides": list(overrides), "summary_commit": code_commit(),
        "random_violations": int(sum(bool(row.get("eval/violation")) for row in random)),
        "violation": [bool(row.get("eval/violation")) for row in learning],
        "success": [bool(row.get("eval/success")) for row in learning],
        # None where a row predates eval/success_ever (benchmarks/rescore_success.py fills it in)
        "success_ever": ([bool(row["eval/success_ever"]) for row in learning]
                         if all("eval/success_ever" in row for row in learning) else None),
        "return": [float(row["eval/return"]) for row in learning],
        "wall_s_per_trial": float(np.mean([row["time/trial_s"] for row in learning])) if learning else math.nan,
    }


def what_it_computes(overrides: list[str]) -> list[str]:
    """Overrides without those that say only how a run runs (threads, device, ...), sorted."""
    return sorted(o for o in overrides if o.split("=")[0].split(".")[0] not in (*HOW_IT_RUNS, "trials"))


def stored_runs(paths: list[Path]) -> dict[tuple[str, str, int], dict]:
    """The runs recorded in earlier invocations' ``results.json`` files, by (task, method, seed);
    where files hold the same one, the run with more learning trials is kept, then the one scored
    by the paper's rule (``success_ever``), then the later file's. A run written before runs
    recorded their ``seed`` takes it from its directory (``.../seed<k>/...``, this benchmark's
    layout); one with neither is refused with the file named."""
    stored: dict[tuple[str, str, int], dict] = {}
    for path in paths:
        try:
            runs = json.loads(path.read_text())["runs"]
        except (OSError, ValueError, KeyError) as error:
            raise SystemExit(f"--stored {path}: not a results.json of this benchmark ({error!r})") from None
        for task, methods in runs.items():
            for method, method_runs in methods.items():
                for run in method_runs:
                    seed = run.get("seed")
                    if seed is None:
                        found = re.search(r"/seed(\d+)/", run.get("run_dir", ""))
                        if found is None:
                            raise SystemExit(f"--stored {path}: a {task} {method} run has no seed; it cannot be "
                                             "matched")
                        seed = int(found.group(1))
                    key = (task, method, int(seed))
                    if key not in stored or (len(run["violation"]), run.get("success_ever") is not None) >= (
                            len(stored[key]["violation"]), stored[key].get("success_ever") is not None):
                        stored[key] = {**run, "seed": int(seed), "file": str(path)}
    return stored


def truncated(run: dict, trials: int) -> dict:
    """A stored run cut to its first ``trials`` learning trials (as ``run_summary`` counts them;
    its ``wall_s_per_trial`` stays the mean over all its trials)."""
    keys = ("violation", "success", "return") + (("success_ever",) if run.get("success_ever") is not None else ())
    return {**run, **{key: run[key][:trials] for key in keys}}


def method_summary(runs: list[dict]) -> dict:
    """Over a method's seeds: violations in the learning trials, the fraction of seeds succeeding
    at each trial (over the trials every seed has), and the first trial where it reaches 90%;
    the same by the paper's rule (``success_ever``) where every seed has it scored, else None
    (``ever_scored`` counts the seeds that have)."""
    trials = min((len(run["success"]) for run in runs), default=0)

    def fractions(key: str) -> list[float]:
        return [float(np.mean([run[key][t] for run in runs])) for t in range(trials)]

    def first_90(fraction: list[float]) -> int | None:
        return next((t + 1 for t, f in enumerate(fraction) if f >= SUCCESS_FRACTION), None)

    fraction = fractions("success")
    scored = sum(run.get("success_ever") is not None for run in runs)
    ever = fractions("success_ever") if runs and scored == len(runs) else None
    violations = sum(sum(run["violation"][:trials]) for run in runs)
    return {
        "seeds": len(runs), "trials": trials, "violations": int(violations), "learning_trials": trials * len(runs),
        "random_violations": int(sum(run["random_violations"] for run in runs)),
        "success_fraction": fraction, "trials_to_90": first_90(fraction),
        "final_success": fraction[-1] if fraction else math.nan,
        "ever_scored": scored, "success_ever_fraction": ever,
        "trials_to_90_ever": None if ever is None else first_90(ever),
        "wall_s_per_trial": float(np.mean([run["wall_s_per_trial"] for run in runs])) if runs else math.nan,
    }


def table(summaries: dict[str, dict[str, dict]]) -> str:
    """The table; "at the end" is ``eval/success``, "any time (paper's rule)" ``eval/success_ever``
    (``-`` with the seeds scored where some seeds lack it)."""
    lines = ["| task | method | seeds x trials | violations (learning trials) | published | "
             "trials to 90% success, any time (paper's rule) | at the end | published | "
             "success at the last trial, any time / at the end | random-trial violations | wall s per trial |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for task, methods in summaries.items():
        for method, s in methods.items():
            violations, to_90 = PUBLISHED.get((task, method), ("", ""))
            reached = "never" if s["trials_to_90"] is None else str(s["trials_to_90"])
            if s["success_ever_fraction"] is None:
                ever = f"- ({s['ever_scored']} of {s['seeds']} seeds scored)"
                last_ever = "-"
            else:
                ever = "never" if s["trials_to_90_ever"] is None else str(s["trials_to_90_ever"])
                last_ever = f"{s['success_ever_fraction'][-1]:.2f}" if s["success_ever_fraction"] else "-"
            lines.append(
                f"| {TASKS[task]} | {method} | {s['seeds']} x {s['trials']} | {s['violations']}/{s['learning_trials']} "
                f"| {violations} | {ever} | {reached} | {to_90} | {last_ever} / {s['final_success']:.2f} | "
                f"{s['random_violations']}/{s['seeds']} | {s['wall_s_per_trial']:.0f} |")
    return "\n".join(lines)


def plot(summaries: dict[str, dict[str, dict]], results: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    fig, axes = plt.subplots(2, len(summaries), figsize=(7.5 * len(summaries), 7), squeeze=False)
    # One colour per method, the same on every task (tab20: distinct for up to 20 rows).
    order = list(dict.fromkeys(method for methods in summaries.values() for method in methods))
    colours = {method: plt.get_cmap("tab20").colors[i % 20] for i, method in enumerate(order)}
    for column, (task, methods) in enumerate(summaries.items()):
        for method, s in methods.items():
            trials, colour = np.arange(1, s["trials"] + 1), colours[method]
            per_trial = np.sum([run["violation"][: s["trials"]] for run in results[task][method]], axis=0)
            axes[0, column].plot(trials, np.cumsum(per_trial), marker="o", color=colour,
                                 label=f"{method} ({s['seeds']} seeds)")
            axes[1, column].plot(trials, s["success_fraction"], marker="o", ls="--", color=colour)
            if s["success_ever_fraction"] is not None:
                axes[1, column].plot(trials, s["success_ever_fraction"], marker="o", color=colour)
        axes[0, column].set_title(TASKS[task])
        axes[0, column].set_ylabel("violations so far (all seeds)")
        axes[1, column].set_ylabel("fraction of seeds succeeding\n(solid: any time, the paper's rule; "
                                   "dashed: at the end)")
        axes[1, column].set_ylim(-0.05, 1.05)
        axes[1, column].axhline(SUCCESS_FRACTION, color="grey", lw=0.8, ls=":")
        axes[1, column].set_xlabel("learning trial (after the random one)")
        for ax in axes[:, column]:
            ax.grid(alpha=0.3)
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        axes[0, column].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    fig.savefig(out, dpi=120, bbox_inches="tight")
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--methods", nargs="+", default=list(DEFAULT_METHODS), choices=list(ROWS))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "safe_exploration")
    parser.add_argument("--stored", type=Path, action="append", default=[], metavar="RESULTS_JSON",
                        help="a results.json of an earlier invocation (the option repeats, one file each): a (task, "
                             "method, seed) recorded there with all its trials and the same overrides is taken from "
                             "it and not trained again (the table then mixes runs of the commits each records)")
    parser.add_argument("--table-only", action="store_true",
                        help="train nothing: the table, plot and raw numbers of the --stored runs alone")
    parser.add_argument("overrides", nargs="*", help="key=value for every run (e.g. threads=1)")
    args = parser.parse_args()
    if args.table_only and not args.stored:
        parser.error("--table-only tabulates --stored runs: name at least one --stored RESULTS_JSON")
    for method in args.methods:
        if not any(method in METHODS[task] for task in args.tasks):
            parser.error(f"--methods {method}: a row of {', '.join(ONLY_ON[method])} only, not of --tasks "
                         + " ".join(args.tasks))
    stored = stored_runs(args.stored)
    results: dict[str, dict[str, list[dict]]] = {}
    summaries: dict[str, dict[str, dict]] = {}
    failed: list[dict] = []

    def record(task: str, method: str, run: dict) -> None:  # and rewrite the raw numbers, run by run
        results.setdefault(task, {}).setdefault(method, []).append(run)
        summaries.setdefault(task, {})[method] = method_summary(results[task][method])
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "results.json").write_text(json.dumps(
            {"seeds": args.seeds, "overrides": args.overrides, "stored": [str(p) for p in args.stored],
             "runs": results, "summary": summaries, "failed": failed}, indent=1))

    for seed in args.seeds:
        for task in args.tasks:
            for method in args.methods:
                if method not in METHODS[task]:
                    continue  # a row of other tasks (ONLY_ON)
                config, extra = METHODS[task][method]
                overrides = [*extra, *args.overrides]
                trials = load_config(str(ROOT / config), [f"seed={seed}", *overrides]).trials
                earlier = stored.get((task, method, seed))
                if earlier is not None:
                    if "overrides" not in earlier or what_it_computes(earlier["overrides"]) != what_it_computes(
                            overrides):
                        raise SystemExit(
                            f"--stored {earlier['file']}: {task} {method} seed {seed} ran with overrides "
                            f"{earlier.get('overrides', '(none recorded)')}, not the requested {overrides}: leave "
                            "that file out, or ask for what it ran")
                    if len(earlier["violation"]) >= trials:
                        record(task, method, truncated(earlier, trials))
                        continue
                if args.table_only:
                    print(f"{task} {method} seed {seed}: " + ("not stored" if earlier is None else
                          f"stored with {len(earlier['violation'])} of {trials} trials") + "; not in the table")
                    continue
                try:
                    run_dir = train(str(ROOT / config), seed, args.out / "runs" / task / method / f"seed{seed}",
                                    overrides)
                except subprocess.CalledProcessError as error:  # one run's failure stops nothing else
                    print(f"{task} {method} seed {seed}: train.py failed (exit {error.returncode}; its error is "
                          "above); left out of the table, retried when the command runs again", file=sys.stderr)
                    failed.append({"task": task, "method": method, "seed": seed, "exit": error.returncode})
                    continue
                record(task, method, run_summary(run_dir, trials, seed, overrides))
    print(table(summaries))
    for run in failed:
        print(f"failed, not in the table: {run['task']} {run['method']} seed {run['seed']} (exit {run['exit']})")
    if not summaries:
        print("no run to tabulate: no plot, no raw numbers written")
        return
    try:
        plot(summaries, results, args.out / "safe_exploration.png")
        print(f"wrote {args.out / 'safe_exploration.png'}")
    except ImportError:
        print("no plot: matplotlib is not installed (pip install -e '.[plot]')")
    print(f"raw numbers: {args.out / 'results.json'}")


if __name__ == "__main__":
    main()
