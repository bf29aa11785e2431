"""Sphinx configuration of the sb3-vgcrl site (``sphinx-build -W -b html docs docs/_build/html``)."""

import os

import sb3_vgcrl

project = "sb3-vgcrl"
author = "the sb3-vgcrl developers"
release = version = sb3_vgcrl.__version__
extensions = ["sphinx.ext.autodoc", "sphinx.ext.mathjax", "sphinx.ext.viewcode", "myst_parser"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build"]
html_theme = "sphinx_rtd_theme"
autodoc_member_order = "bysource"
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_typehints = "description"
myst_heading_anchors = 3
nitpicky = False

# Offline preview (no CDN): SB3_VGCRL_MATHJAX=file:///usr/share/javascript/mathjax/MathJax.js?config=TeX-AMS-MML_HTMLorMML
# (Debian's libjs-mathjax) renders the math from a local MathJax; the published site uses Sphinx's default CDN.
if os.environ.get("SB3_VGCRL_MATHJAX"):
    mathjax_path = os.environ["SB3_VGCRL_MATHJAX"]
