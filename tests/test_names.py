"""One name per concept (issue 44, item 3): q is ``posterior`` in the API, the hyperparameters and the logs, and
the names before the rename still load, with one warning naming the new one."""

import json
import pathlib
import re
import warnings
import zipfile

import pytest

from sb3_vgcrl import VGCRLSAC
from sb3_vgcrl.posterior import FamilyPosterior, PosteriorConfig
from sb3_vgcrl.zoo.hyperparams import check
from sb3_vgcrl.zoo.presets import make_env

PACKAGE = pathlib.Path(__file__).resolve().parents[1] / "sb3_vgcrl"
OLD_ZIP = pathlib.Path(__file__).parent / "data/logs_2cad57b/vgcrl_sac/WindyPointMass2D-v0_1/WindyPointMass2D-v0.zip"
#: where the old names are written on purpose: the map of old to new, and the module kept for old pickles
COMPATIBILITY = {"renames.py", "vgcrl_sac.py", "discriminator.py", "__init__.py", "buffer.py"}


def test_the_package_calls_q_posterior_outside_its_compatibility_code():
    old = re.compile(r"\bdisc_\w+|[dD]iscriminator|\blipschitz\b|train/q_std")
    found = [f"{path.relative_to(PACKAGE)}:{n}: {line.strip()}"
             for path in PACKAGE.rglob("*.py") if path.name not in COMPATIBILITY
             for n, line in enumerate(path.read_text().splitlines(), 1)
             if old.search(line) and not re.search("paper|old name|deprecated|before the rename", line)]
    assert found == []


@pytest.mark.parametrize("old, new", [("disc_learning_rate", "posterior_learning_rate"),
                                      ("disc_batch_size", "posterior_batch_size"),
                                      ("disc_gradient_steps", "posterior_gradient_steps")])
def test_an_old_hyperparameter_key_loads_under_its_new_name_with_one_warning(old, new):
    with pytest.warns(FutureWarning, match=f"-params: '{old}' is renamed '{new}'") as caught:
        checked = check({old: 7, "batch_size": 32}, "-params")
    assert checked == {new: 7, "batch_size": 32}
    assert len([w for w in caught if issubclass(w.category, FutureWarning)]) == 1
    with pytest.raises(ValueError, match=f"'{old}' is the old name of '{new}'; give '{new}' only"):
        check({old: 7, new: 8}, "-params")


def test_old_keyword_arguments_and_attributes_still_work():
    env = make_env("WindyPointMass2D-v0")
    with pytest.warns(FutureWarning, match="'disc_batch_size' is renamed 'posterior_batch_size'"):
        model = VGCRLSAC("MultiInputPolicy", env, disc_batch_size=32, disc_gradient_steps=2, buffer_size=1000)
    assert (model.posterior_batch_size, model.posterior_gradient_steps) == (32, 2)
    with pytest.raises(ValueError, match="'disc_batch_size' is the old name of 'posterior_batch_size'"):
        VGCRLSAC("MultiInputPolicy", env, disc_batch_size=32, posterior_batch_size=64, buffer_size=1000)
    assert isinstance(model.posterior, FamilyPosterior) and isinstance(model.posterior_config, PosteriorConfig)
    with pytest.warns(DeprecationWarning, match="VGCRLSAC.discriminator is renamed VGCRLSAC.posterior"):
        assert model.discriminator is model.posterior
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        model.nope  # noqa: B018


def test_a_zip_saved_before_the_rename_loads_silently_under_the_new_names():
    with zipfile.ZipFile(OLD_ZIP) as archive:
        saved = json.loads(archive.read("data"))
        assert "discriminator.pth" in archive.namelist() and "disc_n_updates" in saved
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no deprecation for a file the user cannot rewrite
        model = VGCRLSAC.load(OLD_ZIP)
    assert model.posterior_n_updates == saved["disc_n_updates"] > 0
    assert model.posterior_learning_rate == saved["disc_learning_rate"]
    assert isinstance(model.posterior_config, PosteriorConfig) and isinstance(model.posterior, FamilyPosterior)
    assert not any(name.startswith("disc_") or name == "discriminator" for name in vars(model))
    assert model.posterior_optimizer is not None and model.posterior_optimizer.state  # Adam's moments came back
