"""Sphinx configuration of the sb3-vgcrl site (``sphinx-build -W -b html docs docs/_build/html``)."""

import os
import re

import sb3_vgcrl

project = "sb3-vgcrl"
author = "the sb3-vgcrl developers"
release = version = sb3_vgcrl.__version__
# sphinx-mathjax-offline (the docs extra) ships MathJax with the site: the math renders without a network
extensions = ["sphinx.ext.autodoc", "sphinx.ext.mathjax", "sphinx-mathjax-offline", "sphinx.ext.viewcode", "myst_parser"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build"]
html_theme = "sphinx_rtd_theme"
autodoc_member_order = "bysource"
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_typehints = "description"
autodoc_typehints_description_target = "documented"  # no type list of undocumented (and private) parameters
myst_heading_anchors = 3
nitpicky = False

# Another MathJax than the shipped one: SB3_VGCRL_MATHJAX=<its URL or file:// path>.
if os.environ.get("SB3_VGCRL_MATHJAX"):
    mathjax_path = os.environ["SB3_VGCRL_MATHJAX"]


def _write_keys_page() -> None:
    """docs/_generated/keys.md: every hyperparameter key of the YAML, read off the code (hyperparams.KEYS and
    the signatures it comes from), so the page cannot drift from what ``train`` accepts."""
    import inspect
    import pathlib

    from sb3_vgcrl.buffer import PosteriorHerReplayBuffer
    from sb3_vgcrl.vgcrl_sac import VGCRLSAC
    from sb3_vgcrl.wrapper import LatentGoalWrapper
    from sb3_vgcrl.zoo.hyperparams import KEYS, init_parameters

    classes = {"model": VGCRLSAC, "buffer": PosteriorHerReplayBuffer, "wrapper": LatentGoalWrapper}
    where = {"model": "`VGCRLSAC` / SAC argument", "buffer": "`replay_buffer_kwargs` (P-HER)",
             "wrapper": "`LatentGoalWrapper` argument", "run": "the `train` command"}
    lines = ["# Hyperparameter keys", "",
             "Every key an entry of the hyperparameter YAML (or `-params key:value`) may set, generated from the code.",
             "Types are the YAML types accepted; values are checked (ranges, choices, shapes) before any folder or",
             "env is made, and an error names the key, the value and what is allowed. The keys of `posterior` are",
             "the fields of `sb3_vgcrl.posterior.PosteriorConfig` (API reference).", "",
             "| key | goes to | YAML types | default |", "| --- | --- | --- | --- |"]
    for key, (types, consumer) in sorted(KEYS.items()):
        default = "(the train command's)"
        if consumer in classes:
            parameter = init_parameters(classes[consumer]).get(key)
            if parameter is not None and parameter.default is not inspect.Parameter.empty:
                default = f"`{parameter.default!r}`".replace("|", "\\|")
        names = ", ".join(t.__name__ if t is not type(None) else "null" for t in types)
        lines.append(f"| `{key}` | {where[consumer]} | {names} | {default} |")
    folder = pathlib.Path(__file__).parent / "_generated"
    folder.mkdir(exist_ok=True)
    text = "\n".join(lines) + "\n"
    page = folder / "keys.md"
    if not page.is_file() or page.read_text() != text:
        page.write_text(text)


_write_keys_page()
suppress_warnings = ["myst.header"]  # the guide pages start at a README section (## or ###) under their own # title


def _public_signature(app, what, name, obj, options, signature, return_annotation):
    """A class's signature without its private parameters (``VGCRLSAC``'s ``_init_setup_model``, SB3's habit)."""
    import inspect

    if what != "class" or signature is None:
        return None
    try:
        parameters = inspect.signature(obj).parameters
    except (TypeError, ValueError):
        return None
    private = [p for p in parameters if p.startswith("_")]
    if not private:
        return None
    for parameter in private:
        signature = re.sub(rf",?\s*{parameter}\s*(:\s*[^,=)]+)?(\s*=\s*[^,)]+)?", "", signature)
    return signature, return_annotation


def setup(app):
    app.connect("autodoc-process-signature", _public_signature)
