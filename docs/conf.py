"""Sphinx configuration of granflow's documentation.

Build (warnings are errors, as in CI)::

    pip install -e ".[docs]"
    python -m sphinx -W --keep-going -b html docs docs/_build/html

The scene reference, the JSON Schema of scenes, the tutorial gallery (each tutorial run, its
figures and printed output kept) and the start-up benchmark's table are generated at build time
by ``docs/_ext/granflow_docs.py`` into ``docs/_generated/``.
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))

import granflow  # noqa: E402

project = "granflow"
author = "granflow contributors"
copyright = "granflow contributors, MIT licence"
release = granflow.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "myst_parser",
    "granflow_docs",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "_generated/tutorial-output"]
templates_path: list[str] = []

# the docstrings are numpydoc
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_rtype = False
napoleon_custom_sections = [("Class attributes", "params_style")]
autodoc_member_order = "bysource"
autodoc_typehints = "description"
# members are listed where wanted (a default "members" makes autodoc describe the attributes of
# a numpydoc Attributes section twice)
autodoc_default_options = {"show-inheritance": True}

myst_heading_anchors = 3
# README.md and benchmarks/README.md are included under a heading of the page that includes
# them, so their first headings are H2 there: the nesting is as meant, not a mistake
suppress_warnings = ["myst.header"]

html_theme = "alabaster"
html_static_path = ["_static"]
html_css_files = ["gallery.css"]
html_title = f"granflow {release}"
html_theme_options = {
    "description": "Transient flows of dense granular suspensions",
    "page_width": "1100px",
    "sidebar_width": "240px",
}
