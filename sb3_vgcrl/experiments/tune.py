"""Hyperparameter search on Ray Tune: Optuna proposes, ASHA stops the trials that fall behind.

    python -m sb3_vgcrl.tune SPACE.yml -f logs/search                 # local Ray: one trial per core
    python -m sb3_vgcrl.tune SPACE.yml -f logs/search --address auto  # an existing Ray cluster
    python -m sb3_vgcrl.tune SPACE.yml -f logs/search --num-samples 50 --metric LGR_z --mode min
"""

import argparse
import copy
import csv
import pathlib
import sys
import tempfile
from typing import Any, Dict, List, Optional, Tuple, Union

import yaml

try:  # the [sweep] extra
    import ray
    from ray import tune
    from ray.tune.schedulers import ASHAScheduler
    from ray.tune.search.optuna import OptunaSearch
except ImportError as error:
    ray = tune = ASHAScheduler = OptunaSearch = None  # type: ignore[assignment,misc]
    _RAY_MISSING: Optional[ImportError] = error
else:
    _RAY_MISSING = None

from sb3_vgcrl.atomic import atomic_open
from sb3_vgcrl.checks import UserError, check_int
from sb3_vgcrl.experiments.sweep import (
    METRICS,
    add_ray_flags,
    check_ray_flags,
    evaluation_rows,
    read_checked_yaml,
    run_folder_of,
    run_trial,
    shipped_file,
)
from sb3_vgcrl.zoo import train
from sb3_vgcrl.zoo.cli import exit_on_user_error
from sb3_vgcrl.zoo.conf_files import close_matches, entry_for, read_file
from sb3_vgcrl.zoo.hyperparams import parse_dict_literal

# Decision: unlike sweep, whose state is its run folders, a search's state is Tune's experiment (the
# Optuna sampler and ASHA's rungs live there): the same command restores it with Tuner.restore,
# continues the unfinished trials with train --resume and samples the rest. A trial ASHA stops gets
# SIGTERM; its run keeps at least the checkpoint of its last evaluation (--save-freq = eval_freq).
# Flags and keys are checked before Ray starts; each distribution's ends (every choice) are checked
# as hyperparameters too.

#: the rest of ``--help`` below the module docstring
USAGE = """A space file, in the grid file's YAML style (``sb3_vgcrl/data/searches/`` has examples)::

    name: cheetah_q                # the search's folder: <-f>/<name>
    env: HalfCheetah-v4
    n_timesteps: 100000            # each trial's budget (ASHA's max_t)
    eval_freq: 10000               # an evaluation (and a report to Tune) every so many env steps
    eval_episodes: 10
    seed: 0                        # every trial's train seed, and Optuna's sampler seed
    conf_file: null                # the base entry's hyperparameter file (default: the package's)
    hyperparams: {learning_starts: 5000}   # over the base entry, for every trial
    space:                         # distributions over any hyperparameter; nested keys with dots
      posterior_learning_rate: {loguniform: [1.0e-5, 1.0e-3]}
      spectral_norm: {choice: [0.0, 1.0, 2.0]}
      posterior.log_std_min: {uniform: [-3.0, -0.5]}
      n_sampled_goal: {randint: [0, 5]}    # integers low .. high - 1 (Tune's randint)
    num_samples: 20
    metric: F                      # any metric a trial reports: F, F_sem, LGR_z, LGR_v, coverage, ...
    mode: max
    asha: {grace_period: 20000, reduction_factor: 3}   # env steps before a trial can be stopped; halving rate

Each trial is a ``train`` run like a sweep's (the trial runner is :func:`sb3_vgcrl.experiments.sweep.run_trial`), in
``<-f>/<name>/<trial id>/vgcrl_sac/<Env>_1``, from its own hyperparameter file ``<trial id>/conf.yml``
(the base entry with the trial's sample). It reports at every evaluation; ASHA (``time_attr`` =
``timesteps``) stops a trial whose metric is below the rung's cut.

When the search ends: ``best.yml``, the best trial's entry (by its last report of the metric) as a
hyperparameter file that ``train --env <Env> -conf best.yml`` loads as it is, and ``trials.csv`` /
``trials.md``, every trial's sample, steps, last metric and whether ASHA stopped it early.
"""

SPACE_KEYS: Dict[str, Union[type, Tuple[type, ...]]] = {
    "name": str, "env": str, "n_timesteps": (int, float), "eval_freq": int, "eval_episodes": int, "seed": int,
    "conf_file": (str, type(None)), "hyperparams": dict, "space": dict, "num_samples": int, "metric": str,
    "mode": str, "asha": dict,
}
#: a distribution's name -> how many numbers it takes (2: low and high; 0: a list of choices)
DISTRIBUTIONS = {"uniform": 2, "loguniform": 2, "randint": 2, "choice": 0}
ASHA_KEYS = ("grace_period", "reduction_factor")


def load_space(path: pathlib.Path) -> Dict[str, Any]:
    """The space file, checked: keys, types, distributions, metric and mode.

    :raises UserError: naming the file, the key, the value and what is allowed.
    """
    spec = read_checked_yaml(path, "space", SPACE_KEYS, ("env", "n_timesteps", "space"))
    spec = {"name": path.stem, "eval_freq": 10_000, "eval_episodes": 10, "seed": 0, "conf_file": None,
            "hyperparams": {}, "num_samples": 10, "metric": "F", "mode": "max", "asha": {}, **spec}
    spec["n_timesteps"] = int(spec["n_timesteps"])
    for key, minimum in (("n_timesteps", 1), ("eval_freq", 1), ("eval_episodes", 1), ("num_samples", 1), ("seed", 0)):
        check_int(f"{path}: {key}", spec[key], minimum=minimum)
    for key, value in spec["space"].items():
        check_distribution(f"{path}: space: {key}", value)
    for key, value in spec["asha"].items():
        if key not in ASHA_KEYS:
            raise UserError(f"{path}: asha: unknown key {key!r}; allowed: {', '.join(ASHA_KEYS)}")
        check_int(f"{path}: asha: {key}", value, minimum=1 if key == "grace_period" else 2)
    check_metric(f"{path}: metric", spec["metric"], spec["mode"])
    grace_period = spec["asha"].get("grace_period", spec["eval_freq"])
    if grace_period > spec["n_timesteps"]:
        where = "asha: grace_period" if "grace_period" in spec["asha"] else "eval_freq (ASHA's grace period by default)"
        raise UserError(f"{path}: {where} {grace_period} is over n_timesteps {spec['n_timesteps']}: ASHA could never "
                        f"stop a trial; give n_timesteps >= {grace_period} or a smaller grace period")
    return spec


def check_distribution(where: str, value: Any) -> None:
    """``{name: [low, high]}`` or ``{choice: [values]}``, one name of :data:`DISTRIBUTIONS`."""
    if not isinstance(value, dict) or len(value) != 1 or next(iter(value)) not in DISTRIBUTIONS:
        raise UserError(f"{where}: {value!r} must be one of {{uniform: [low, high]}}, {{loguniform: [low, high]}}, "
                        f"{{randint: [low, high]}}, {{choice: [values]}}")
    (name, args), = value.items()
    if not isinstance(args, list) or not args:
        raise UserError(f"{where}: {name} needs a list, got {args!r}")
    if DISTRIBUTIONS[name] == 2:
        if len(args) != 2 or not all(isinstance(a, (int, float)) and not isinstance(a, bool) for a in args) \
                or not args[0] < args[1] or (name == "loguniform" and args[0] <= 0):
            raise UserError(f"{where}: {name} needs [low, high] with low < high" + (" and low > 0" if name == "loguniform"
                                                                                  else "") + f", got {args!r}")
        if name == "randint" and not all(isinstance(a, int) for a in args):
            raise UserError(f"{where}: randint needs integers, got {args!r}")


def check_metric(where: str, metric: str, mode: str) -> None:
    if metric not in METRICS:
        raise UserError(f"{where}: {metric!r} is not a reported metric{close_matches(metric, METRICS)}; "
                        f"allowed: {', '.join(METRICS)}")
    if mode not in ("max", "min"):
        raise UserError(f"{where}: mode {mode!r}; allowed: max, min")


def domain(value: Dict[str, List[Any]]) -> Any:
    """The Tune search domain of a checked distribution."""
    (name, args), = value.items()
    return tune.choice(args) if name == "choice" else getattr(tune, name)(*args)


def candidates(value: Dict[str, List[Any]]) -> List[Any]:
    """The values a check tries for a distribution: its ends, or every choice."""
    (name, args), = value.items()
    return list(args) if name == "choice" else [args[0], args[1] - 1 if name == "randint" else args[1]]


def with_sample(entry: Dict[str, Any], sample: Dict[str, Any]) -> Dict[str, Any]:
    """The entry with each sampled value set; ``a.b`` sets key ``b`` of the mapping ``a`` (a string
    ``dict(...)`` there is read first), keeping its other keys."""
    result = copy.deepcopy(entry)
    for dotted, value in sample.items():
        *parents, key = dotted.split(".")
        node = result
        for parent in parents:
            child = node.get(parent, {})
            if isinstance(child, str):
                child = parse_dict_literal(child)
            if not isinstance(child, dict):
                raise UserError(f"space: {dotted}: {parent!r} is {child!r}, not a mapping")
            node[parent] = child
            node = child
        node[key] = value
    return result


def base_entry(spec: Dict[str, Any]) -> Dict[str, Any]:
    """The env's entry in the base file, with the space file's ``hyperparams`` over it."""
    source = spec["conf_file"] or "the package's vgcrl_sac.yml"
    return {**entry_for(spec["env"], read_file(spec["conf_file"]), source), **spec["hyperparams"],
            "n_timesteps": spec["n_timesteps"]}


def train_argv(spec: Dict[str, Any], conf: pathlib.Path) -> List[str]:
    return ["--env", spec["env"], "-conf", str(conf), "--seed", str(spec["seed"]), "--verbose", "0",
            "--eval-freq", str(spec["eval_freq"]), "--eval-episodes", str(spec["eval_episodes"]),
            "--save-freq", str(spec["eval_freq"]), "--save-replay-buffer"]


def check_space(spec: Dict[str, Any], log_folder: str) -> None:
    """The base entry, and the base entry with each end or choice of each distribution, checked as
    ``train`` checks them (through a hyperparameter file in a temporary folder)."""
    entry = base_entry(spec)
    tries: List[Tuple[str, Dict[str, Any]]] = [("the base entry", {})] + [(f"space: {key} = {value!r}", {key: value})
                                        for key, dist in spec["space"].items() for value in candidates(dist)]
    with tempfile.TemporaryDirectory() as folder:
        conf = pathlib.Path(folder) / "check.yml"
        for what, sample in tries:
            conf.write_text(yaml.safe_dump({spec["env"]: with_sample(entry, sample)}, sort_keys=False))
            try:
                args = train.build_parser().parse_args(train_argv(spec, conf) + ["-f", log_folder])
                train.check_flags(args)
                train.resolve_config(args)
            except ValueError as error:
                raise UserError(f"{what}: {error}") from None


def run_search_trial(config: Dict[str, Any]) -> None:
    """Tune's function trainable: this trial's hyperparameter file, then :func:`sweep.run_trial`."""
    spec, log_root = config["spec"], pathlib.Path(config["log_root"])
    name = tune.get_context().get_trial_id()
    conf = log_root / name / "conf.yml"
    if not conf.is_file():
        with atomic_open(conf, "w") as file:
            yaml.safe_dump({spec["env"]: with_sample(config["base"], config["params"])}, file, sort_keys=False)
    trial = {"name": name, "env": spec["env"], "argv": train_argv(spec, conf)}
    run_trial({"trial": trial, "log_root": str(log_root), "poll_s": config["poll_s"],
               "cpus_per_trial": config["cpus_per_trial"]})


def trial_rows(results: Any, spec: Dict[str, Any], log_root: pathlib.Path) -> List[Dict[str, Any]]:
    """One row per trial: id, the sample, steps reached, the last value of the metric, stopped early."""
    rows = []
    for result in results:
        trial_id = pathlib.Path(result.path).name
        evaluations = evaluation_rows(run_folder_of(log_root, {"name": trial_id, "env": spec["env"]}))
        last = evaluations[-1] if evaluations else {}
        steps = int(last.get("timesteps", 0))
        rows.append({"trial": trial_id, **{key: result.config["params"][key] for key in spec["space"]},
                     "timesteps": steps, spec["metric"]: last.get(spec["metric"], float("nan")),
                     "stopped_early": steps < spec["n_timesteps"] and result.error is None,
                     "error": "" if result.error is None else type(result.error).__name__})
    return rows


def best_row(rows: List[Dict[str, Any]], spec: Dict[str, Any]) -> Optional[Dict[str, Any]]:
    """The trial with the best last report of the metric (NaN never wins)."""
    scored = [r for r in rows if r[spec["metric"]] == r[spec["metric"]]]
    if not scored:
        return None
    pick = max if spec["mode"] == "max" else min
    return pick(scored, key=lambda r: r[spec["metric"]])


def write_outputs(rows: List[Dict[str, Any]], spec: Dict[str, Any], log_root: pathlib.Path) -> Optional[pathlib.Path]:
    """Write ``trials.csv``, ``trials.md`` and ``best.yml`` (see the module's docstring).

    :return: best.yml or None."""
    with atomic_open(log_root / "trials.csv", "w") as file:
        writer = csv.DictWriter(file, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    keys = list(rows[0])
    lines = ["| " + " | ".join(keys) + " |", "|" + " --- |" * len(keys)]
    lines += ["| " + " | ".join(f"{r[k]:.4g}" if isinstance(r[k], float) else str(r[k]) for k in keys) + " |"
              for r in sorted(rows, key=lambda r: r["trial"])]
    with atomic_open(log_root / "trials.md", "w") as file:
        file.write("\n".join(lines) + "\n")
    best = best_row(rows, spec)
    if best is None:
        return None
    entry = yaml.safe_load((log_root / best["trial"] / "conf.yml").read_text())
    with atomic_open(log_root / "best.yml", "w") as file:
        file.write(f"# search {spec['name']}: trial {best['trial']}, {spec['metric']} = {best[spec['metric']]:.4g} "
                   f"({spec['mode']}) at {best['timesteps']} steps\n")
        file.write(f"#   python -m sb3_vgcrl.train --env {spec['env']} -conf {log_root / 'best.yml'}\n")
        yaml.safe_dump(entry, file, sort_keys=False)
    return log_root / "best.yml"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m sb3_vgcrl.tune", description=__doc__ + "\n" + USAGE,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("space", help="space YAML (see above), or a shipped search's name (halfcheetah_q)")
    parser.add_argument("-f", "--log-folder", default="logs", help="the search goes to <log folder>/<name>")
    add_ray_flags(parser)
    parser.add_argument("--num-samples", type=int, default=None, help="trials to sample (over the file's num_samples)")
    parser.add_argument("--metric", default=None, help="the metric ASHA and the best entry go by (over the file's)")
    parser.add_argument("--mode", default=None, choices=["max", "min"], help="max or min (over the file's)")
    return parser


def search(argv: Optional[List[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    check_ray_flags(args)
    spec = load_space(shipped_file(args.space, "searches"))
    for key in ("num_samples", "metric", "mode"):
        if getattr(args, key) is not None:
            spec[key] = getattr(args, key)
    check_int("--num-samples", spec["num_samples"], minimum=1)
    check_metric("--metric", spec["metric"], spec["mode"])
    if _RAY_MISSING is not None:
        raise UserError(f"tune: needs Ray Tune and Optuna ({_RAY_MISSING}); install them with pip install -e \".[sweep]\"")
    check_space(spec, args.log_folder)
    log_root = (pathlib.Path(args.log_folder) / spec["name"]).resolve()
    log_root.mkdir(parents=True, exist_ok=True)

    ray.init(address=args.address, num_cpus=args.num_cpus if args.address is None else None,
             include_dashboard=False, log_to_driver=False, configure_logging=False)
    trainable = tune.with_resources(run_search_trial, {"cpu": args.cpus_per_trial})
    experiment = log_root / "_tune" / spec["name"]
    if tune.Tuner.can_restore(str(experiment)):
        print(f"Search {spec['name']}: continuing {experiment}", flush=True)
        tuner = tune.Tuner.restore(str(experiment), trainable, resume_unfinished=True, resume_errored=True)
    else:
        metric, mode = spec["metric"], spec["mode"]
        tuner = tune.Tuner(
            trainable,
            param_space={"params": {key: domain(value) for key, value in spec["space"].items()}, "spec": spec,
                         "base": base_entry(spec), "log_root": str(log_root), "poll_s": args.poll,
                         "cpus_per_trial": args.cpus_per_trial},
            tune_config=tune.TuneConfig(
                search_alg=OptunaSearch(metric=metric, mode=mode, seed=spec["seed"]),
                scheduler=ASHAScheduler(time_attr="timesteps", metric=metric, mode=mode, max_t=spec["n_timesteps"],
                                        grace_period=spec["asha"].get("grace_period", spec["eval_freq"]),
                                        reduction_factor=spec["asha"].get("reduction_factor", 3)),
                num_samples=spec["num_samples"], max_concurrent_trials=args.max_concurrent,
                trial_dirname_creator=lambda t: t.trial_id),
            run_config=tune.RunConfig(name=spec["name"], storage_path=str(log_root / "_tune"), verbose=1,
                                      failure_config=tune.FailureConfig(max_failures=0)),
        )
        print(f"Search {spec['name']}: {spec['num_samples']} trials of {spec['env']} on Ray "
              f"({ray.cluster_resources().get('CPU', 0):.0f} CPUs), Optuna + ASHA on {metric} ({mode}); "
              f"runs in {log_root}", flush=True)
    results = tuner.fit()
    rows = trial_rows(results, spec, log_root)
    best = write_outputs(rows, spec, log_root) if rows else None
    stopped = sum(r["stopped_early"] for r in rows)
    print(f"Search {spec['name']}: {len(rows)} trials, {stopped} stopped early by ASHA, {results.num_errors} failed; "
          f"table: {log_root / 'trials.md'}")
    if best is not None:
        print(f"Best: {best}  (python -m sb3_vgcrl.train --env {spec['env']} -conf {best})")
    return 0 if best is not None and results.num_errors == 0 else 1


def main(argv: Optional[List[str]] = None) -> int:
    return exit_on_user_error(search, argv)


if __name__ == "__main__":
    sys.exit(main())
