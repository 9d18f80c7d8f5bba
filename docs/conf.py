"""Sphinx configuration of the greybox documentation site.

Build: ``python -m sphinx -W -b html docs docs/_build/html`` (warnings are errors, as in CI). The API reference
(docs/api/), the CLI reference and the example gallery (docs/auto_examples/) are generated from the code at build
time by the extensions in docs/_ext/; none of their output is committed.
"""

import os
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(DOCS / "_ext"))

from greybox import __version__  # noqa: E402

project = "greybox"
author = "greybox developers"
copyright = "greybox developers (BSD-3-Clause)"
version = release = __version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "greybox_api",
    "greybox_cli",
    "greybox_gallery",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "**/.ipynb_checkpoints", "Thumbs.db", ".DS_Store"]
templates_path = []

# MyST: the narrative pages are Markdown with $…$ math, tables and relative image paths; headings get anchors down
# to level 4 so that [text](page.md#a-heading) links resolve.
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist", "attrs_inline"]
myst_heading_anchors = 4

# autodoc + numpydoc: the docstrings are numpydoc; class members are documented by autodoc's :members:, so
# numpydoc's own member tables are off (they would list every member twice).
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "none"  # the numpydoc Parameters sections give the types; expanded aliases (ArrayLike) made signatures unreadable
autodoc_preserve_defaults = True
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_attributes_as_param_list = False
numpydoc_validation_checks = set()

html_theme = "pydata_sphinx_theme"
html_title = f"greybox {__version__}"
html_static_path = ["_static"]
html_css_files = ["greybox.css"]
html_theme_options = {
    "navigation_depth": 2,
    "show_toc_level": 2,
    "secondary_sidebar_items": ["page-toc"],
    "footer_start": ["copyright"],
    "footer_end": ["sphinx-version"],
}
html_show_sourcelink = False
# pages without sub-pages need no section navigation
html_sidebars = {page: [] for page in ("index", "cli", "changelog", "getting_started", "theory", "references")}
# "--plot" in a docstring or page stays two hyphens (no en dash); quotes and ellipses are still typeset
smartquotes_action = "qe"

# The example gallery (docs/_ext/greybox_gallery.py): every script in examples/ is run as `python examples/X.py ARGS`
# at build time, except those listed in `gallery_not_run`, which are shown with their committed results.
gallery_examples_dir = str(ROOT / "examples")
gallery_output_dir = "auto_examples"
gallery_arguments = {
    "seed_2_5.py": ["--plot", "{out}/seed_2_5.png"],
    "cd_arm.py": ["--plot", "{out}/cd_arm.png"],
}
gallery_not_run = {
    "scurve_wave_map.py": "it computes 15 wave-optics curves and fits (about 3 minutes); its table is in "
    ":doc:`/scurve_fit`.",
    "dvd_focus_case_study.py": "it takes about 70 s and writes docs/dvd_case_study.md and docs/dvd_case_study/; "
    "its committed report is :doc:`/dvd_case_study`.",
}
gallery_timeout_s = int(os.environ.get("GREYBOX_GALLERY_TIMEOUT", "600"))
gallery_committed_figures = {
    "dvd_focus_case_study.py": ["dvd_case_study/fig_4_2_syp.png", "dvd_case_study/fig_4_3_psd_15hz.png",
                                "dvd_case_study/fig_3_4_startup.png", "dvd_case_study/fig_radial_jump.png"],
    "cd_arm.py": ["cd_arm.png"],
}
