"""Sphinx configuration of the sb3-equivariant documentation (Markdown pages through MyST, the API from docstrings)."""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # document the code of this checkout, not another installed copy

from sb3_equivariant import __version__  # noqa: E402

project = "sb3-equivariant"
author = "the sb3-equivariant authors"
copyright = "the sb3-equivariant authors, MIT licence"
version = release = __version__

extensions = ["myst_parser", "sphinx.ext.autodoc"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
# docs/results/ holds the committed comparison results (summary.md, figures, CSVs, runs): the results pages include
# their summaries and figures by relative path, so they are no source pages of their own
exclude_patterns = ["_build", "results", "results/**", "Thumbs.db", ".DS_Store"]

myst_enable_extensions = ["colon_fence"]
myst_heading_anchors = 3

# SB3-style reST docstrings (``:param x:``); only the package's own docstrings, not those its classes inherit from
# SB3, torch or gymnasium
autodoc_member_order = "bysource"
autodoc_inherit_docstrings = False
autodoc_typehints = "description"
autodoc_typehints_description_target = "documented"

html_theme = "furo"
html_title = f"sb3-equivariant {release}"
html_static_path: list[str] = []
