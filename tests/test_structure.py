"""The package's shape: no import circles, module-level imports, one YAML, the console script."""

import ast
import json
import pathlib
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC

import sb3_vgcrl
from sb3_vgcrl import VGCRLSAC, LatentGoalWrapper
from sb3_vgcrl.checks import UserError
from sb3_vgcrl.zoo import evaluate
from sb3_vgcrl.zoo.cli import COMMAND_MODULES, COMMANDS
from sb3_vgcrl.zoo.conf_files import entry_for, read_file
from sb3_vgcrl.zoo.hyperparams import _NOT_KEYS, KEYS, RunConfig, check_ranges, init_parameters
from sb3_vgcrl.zoo.runs import load_run

PACKAGE = pathlib.Path(sb3_vgcrl.__file__).parent
ROOT = PACKAGE.parent


def imports_of(path: pathlib.Path):
    """The sb3_vgcrl modules a module imports (but the :data:`DEFERRED` ones it imports on use, inside a
    function: they are not part of its import order), and the lines of imports inside functions (a module-level
    ``try: import ...`` for an optional dependency is at module level)."""
    tree = ast.parse(path.read_text())
    names, local = set(), []
    deferred = {id(n) for f in ast.walk(tree) if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))
                for n in ast.walk(f) if isinstance(n, ast.Import) and {a.name for a in n.names} <= DEFERRED}
    for node in ast.walk(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)) and id(node) not in deferred:
            modules = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
            names |= {m for m in modules if m.startswith("sb3_vgcrl.") or m == "sb3_vgcrl"}
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            local += [n.lineno for n in ast.walk(node) if isinstance(n, (ast.Import, ast.ImportFrom))
                      and not ({a.name for a in n.names} if isinstance(n, ast.Import) else {n.module}) <= DEFERRED]
    return names, local


#: the only modules imported inside functions, on use: each adds 0.5-1 s to the start of every command
#: (``test_a_command_starts_without_the_slow_imports``)
DEFERRED = {"sb3_vgcrl.zoo.plots", "scipy.stats", "wandb"}


def module_name(path: pathlib.Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def test_no_import_circles_between_modules():
    graph = {module_name(p): imports_of(p)[0] for p in PACKAGE.rglob("*.py")}
    graph = {m: {d for d in deps if d in graph and d != "sb3_vgcrl" and d != m} for m, deps in graph.items()}
    visiting, done = set(), set()

    def visit(module, chain):
        assert module not in visiting, f"import circle: {' -> '.join(chain + [module])}"
        if module in done:
            return
        visiting.add(module)
        for dep in sorted(graph[module]):
            visit(dep, chain + [module])
        visiting.discard(module)
        done.add(module)

    for module in sorted(graph):
        visit(module, [])


#: the package's layers, lowest first, by folder: a module imports its own layer's modules and lower layers' only
LAYERS = ("sb3_vgcrl", "sb3_vgcrl.zoo", "sb3_vgcrl.experiments", "sb3_vgcrl.experts")


def layer_of(module: str) -> int:
    return max(i for i, layer in enumerate(LAYERS) if module == layer or module.startswith(layer + "."))


def is_command_entry(module: str) -> bool:
    """``sb3_vgcrl.<command>``: what ``python -m sb3_vgcrl.<command>`` runs, the command's own module's ``main``."""
    return module.count(".") == 1 and COMMAND_MODULES.get(module.split(".")[1]) not in (None, module)


def test_layers_import_downward_only():
    """The SB3 extension imports no module of the rl-zoo layer, which imports no experiment tool, which imports no
    expert tool; the command entries import their command and nothing else of the package; the package's face
    (``__init__``) imports the extension only (the preset entry points are read from the zoo layer on use)."""
    graph = {module_name(p): imports_of(p)[0] for p in PACKAGE.rglob("*.py")}
    for module, deps in sorted(graph.items()):
        deps = {d for d in deps if d != "sb3_vgcrl"}
        if is_command_entry(module):
            assert deps == {COMMAND_MODULES[module.split(".")[1]]}, (module, deps)
            continue
        upward = sorted(d for d in deps if layer_of(d) > layer_of(module))
        assert not upward, f"{module} imports a higher layer: {upward}"
    entries = sorted(m for m in graph if is_command_entry(m))
    assert entries == sorted(f"sb3_vgcrl.{c}" for c in COMMANDS if c != "experts"), entries


def test_importing_the_package_loads_the_extension_only():
    code = "import sys, sb3_vgcrl; print(sorted(m for m in sys.modules if m.startswith('sb3_vgcrl.')))"
    loaded = json.loads(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                       check=True).stdout.replace("'", '"'))
    assert loaded and all(layer_of(m) == 0 and not is_command_entry(m) for m in loaded), loaded
    assert len(sb3_vgcrl.__all__) <= 12 and all(getattr(sb3_vgcrl, name) is not None for name in sb3_vgcrl.__all__)
    from sb3_vgcrl.zoo.presets import preset_model

    assert sb3_vgcrl.preset_model is preset_model
    with pytest.warns(DeprecationWarning, match="use sb3_vgcrl.posterior.PosteriorConfig"):
        assert sb3_vgcrl.PosteriorConfig.__module__ == "sb3_vgcrl.posterior"
    from sb3_vgcrl.posterior import FamilyPosterior

    with pytest.warns(DeprecationWarning, match="use sb3_vgcrl.posterior.FamilyPosterior"):
        assert sb3_vgcrl.Discriminator is FamilyPosterior
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        sb3_vgcrl.nope  # noqa: B018


def test_every_module_imports_at_module_level():
    for path in sorted(PACKAGE.rglob("*.py")):
        _, local = imports_of(path)
        assert not local, f"{path.name} imports inside functions at lines {local}"


def test_a_command_starts_without_the_slow_imports():
    """train's and evaluate's start (bad input is refused in about 2.5 s here, not 7.4 s) imports neither
    matplotlib, scipy.stats, wandb nor torch._dynamo (which building any torch optimizer imports)."""
    code = ("import sys, sb3_vgcrl.zoo.train, sb3_vgcrl.zoo.evaluate, sb3_vgcrl.zoo.enjoy; "
            "print(sorted(m for m in ('matplotlib', 'scipy.stats', 'wandb', 'torch._dynamo') if m in sys.modules))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "[]"


def test_one_copy_of_the_hyperparameter_file():
    for name in ("vgcrl_sac.yml", "metra.yml"):
        zoo = ROOT / "zoo_hyperparams" / name
        assert zoo.is_symlink() and zoo.resolve() == (PACKAGE / "data" / name).resolve()


@pytest.mark.slow
def test_console_script_runs_the_commands():
    script = pathlib.Path(sys.executable).with_name("sb3-vgcrl")
    result = subprocess.run([str(script), "train", "--help"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and "--env" in result.stdout
    result = subprocess.run([str(script), "--help"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and "What the commands share" not in result.stdout, "users' help, not the module's"
    for command, text in COMMANDS.items():
        assert command in result.stdout and text.split()[0] in result.stdout
    result = subprocess.run([str(script), "fly"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "invalid choice: 'fly'" in result.stderr


def test_model_keys_come_from_the_algorithm_signature():
    sac = set(init_parameters(SAC)) - _NOT_KEYS["model"]
    ours = set(init_parameters(VGCRLSAC)) - _NOT_KEYS["model"]
    model_keys = {key for key, (_, consumer) in KEYS.items() if consumer == "model"}
    assert sac < ours and model_keys == ours
    assert {"optimize_memory_usage", "stats_window_size", "n_steps", "posterior_learning_rate"} <= model_keys
    assert KEYS["learning_rate"][0] == (int, float, str)  # float | Schedule: numbers and lin_<v>
    assert KEYS["train_freq"][0] == (int, list)
    assert KEYS["goal_indices"] == ((list, type(None)), "wrapper")
    assert KEYS["n_sampled_goal"] == ((int,), "buffer")


def test_sac_options_p_her_cannot_honour_are_refused_before_a_model_is_built():
    for key, value, allowed in (("n_steps", 3, "allowed: 1"), ("optimize_memory_usage", True, "allowed: false")):
        with pytest.raises(ValueError, match=f"{key}: .*{allowed}, got {value}"):
            check_ranges({key: value})
        with pytest.raises(ValueError, match=f"{key}: "):
            VGCRLSAC("MultiInputPolicy", LatentGoalWrapper(gym.make("WindyPointMass2D-v0")), **{key: value})
    check_ranges({"n_steps": 1, "optimize_memory_usage": False, "stats_window_size": 10})
    with pytest.raises(ValueError, match="stats_window_size: "):
        check_ranges({"stats_window_size": 0})


def test_run_config_is_resolved_once_and_reads_back_equal():
    config = RunConfig.from_hyperparams(entry_for("Ant-v4", read_file(), "file"), where="file")
    assert config.n_timesteps == 1_000_000 and isinstance(config.n_timesteps, int)
    assert config.wrapper["latent_dim"] == 2 and "n_sampled_goal" in config.buffer and "posterior" in config.model
    assert RunConfig.from_hyperparams(config.hyperparams()) == config
    arguments = RunConfig.from_hyperparams({"learning_rate": "lin_1e-3", "n_sampled_goal": 2}).model_arguments()
    assert arguments["learning_rate"](1.0) == pytest.approx(1e-3) and arguments["replay_buffer_kwargs"] == {"n_sampled_goal": 2}
    with pytest.raises(UserError, match="here: unknown hyperparameter 'gama' .*gamma"):
        RunConfig.from_hyperparams({"gama": 0.9}, where="here")


@pytest.mark.slow
def test_a_run_saved_before_the_restructuring_loads_and_acts_as_it_did(capsys):
    """tests/data/logs_2cad57b: a tiny WindyPointMass2D run (SN c=2, tanh MLP q) written by commit 2cad57b."""
    logs = ROOT / "tests" / "data" / "logs_2cad57b"
    expected = json.loads((logs / "expected.json").read_text())
    trained = load_run(str(logs), "WindyPointMass2D-v0", device="cpu")
    assert trained.model.num_timesteps == expected["num_timesteps"] == 1200
    assert trained.config.model["spectral_norm"] == 2.0 and trained.config.n_timesteps == 1200
    with th.no_grad():
        log_q = trained.model.posterior.log_prob(th.tensor(expected["latents"]), th.tensor(expected["goals"]))
    np.testing.assert_allclose(log_q.numpy(), expected["log_q"], rtol=1e-5, atol=1e-6)
    obs = {key: np.array(value, dtype=np.float32) for key, value in expected["observation"].items()}
    np.testing.assert_allclose(trained.model.predict(obs, deterministic=True)[0], expected["action"], rtol=1e-5, atol=1e-6)
    assert evaluate.main(["-f", str(logs), "--env", "WindyPointMass2D-v0", "--n-episodes", "2", "--device", "cpu"]) == 0
    assert "WindyPointMass2D-v0" in capsys.readouterr().out


def test_rl_zoo_torch_names_in_policy_kwargs_go_through_a_fixed_table():
    """rl-zoo writes ``policy_kwargs: "dict(activation_fn=nn.Tanh)"``; the name is kept in the config (YAML) and
    becomes the class for the model; anything outside the table is refused, nothing is evaluated."""
    import torch as th

    from sb3_vgcrl import VGCRLSAC
    from sb3_vgcrl.zoo.hyperparams import RunConfig, check_ranges
    from tests.helpers import pendulum

    config = RunConfig.from_hyperparams({"policy_kwargs": "dict(activation_fn=nn.Tanh, net_arch=dict(pi=[16], qf=[8]), "
                                                          "optimizer_class=th.optim.RMSprop)", "learning_starts": 50})
    assert config.model["policy_kwargs"]["activation_fn"] == "nn.Tanh", "the config keeps the name"
    arguments = config.model_arguments()
    model = VGCRLSAC("MultiInputPolicy", pendulum(), **arguments)
    assert any(isinstance(m, th.nn.Tanh) for m in model.actor.modules()) and type(model.actor.optimizer) is th.optim.RMSprop
    model.learn(80)
    mapping = RunConfig.from_hyperparams({"policy_kwargs": {"activation_fn": "torch.nn.ELU"}})
    assert mapping.model_arguments()["policy_kwargs"]["activation_fn"] is th.nn.ELU
    with pytest.raises(ValueError, match=r"os.system is not a name this package reads; allowed: nn.ReLU"):
        RunConfig.from_hyperparams({"policy_kwargs": "dict(activation_fn=os.system)"})
    with pytest.raises(ValueError, match=r"policy_kwargs.activation_fn: 'nn.Nope' is not a name"):
        check_ranges({"policy_kwargs": {"activation_fn": "nn.Nope"}})


def test_every_module_says_what_it_is_for_in_at_most_ten_lines():
    long = {str(p.relative_to(PACKAGE)): len(doc.strip().splitlines()) for p in PACKAGE.rglob("*.py")
            if (doc := ast.get_docstring(ast.parse(p.read_text()), clean=False)) and len(doc.strip().splitlines()) > 10}
    missing = [str(p.relative_to(PACKAGE)) for p in PACKAGE.rglob("*.py")
               if p.read_text().strip() and not ast.get_docstring(ast.parse(p.read_text()))]
    assert not long and not missing, (long, missing)


def test_no_module_is_over_600_lines():
    long = {str(p.relative_to(PACKAGE)): n for p in PACKAGE.rglob("*.py") if (n := len(p.read_text().splitlines())) > 600}
    assert not long, long


def test_the_training_path_does_not_import_the_expert_tools():
    """train, evaluate, sweep and table read target-state sets through sb3_vgcrl.target_states; the expert's
    training and collection (sb3_vgcrl.experts) are tools apart."""
    graph = {module_name(p): imports_of(p)[0] for p in PACKAGE.rglob("*.py")}
    for start in ("sb3_vgcrl.zoo.train", "sb3_vgcrl.zoo.evaluate", "sb3_vgcrl.experiments.sweep", "sb3_vgcrl.experiments.table"):
        seen, todo = set(), [start]
        while todo:
            module = todo.pop()
            if module not in seen:
                seen.add(module)
                todo += [d for d in graph.get(module, ()) if d in graph]
        assert not {m for m in seen if m.startswith("sb3_vgcrl.experts")}, start
        assert "sb3_vgcrl.target_states" in seen, start


def test_an_old_models_q_config_has_every_field_a_new_one_has():
    """A PosteriorConfig pickled before ``kwargs`` existed (logs_2cad57b) gets every later field at its default."""
    import dataclasses

    from sb3_vgcrl.posterior import PosteriorConfig

    trained = load_run(str(ROOT / "tests" / "data" / "logs_2cad57b"), "WindyPointMass2D-v0", device="cpu")
    for config in (trained.model.posterior_config, trained.model.posterior.config):
        assert isinstance(config, PosteriorConfig)
        text = repr(config)
        for field in dataclasses.fields(PosteriorConfig):
            assert f"{field.name}=" in text and hasattr(config, field.name), field.name
        assert config.kwargs == {} and not config.custom and config.family == "gaussian"
