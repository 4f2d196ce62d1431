"""Sphinx configuration of the torchrl_herdt documentation.

Build it with ``bash .ci/docs`` (``sphinx-build -W --keep-going -b html docs docs/_build/html``:
every warning fails the build). MyST reads the markdown pages, MyST-NB executes the tutorials
under ``docs/tutorials/`` at build time (a cell that raises fails the build), and autodoc /
autosummary build the API reference from the packages' ``__all__`` (a public name left out of
``docs/api/`` fails the build too, see :func:`check_public_names_documented`).
"""

from __future__ import annotations

import importlib
import inspect
import os
import sys
from pathlib import Path

from docutils import nodes
from sphinx.addnodes import download_reference, pending_xref
from sphinx.pycode import ModuleAnalyzer
from sphinx.transforms import SphinxTransform
from sphinx.util import logging

import torchrl_herdt

DOCS = Path(__file__).resolve().parent
REPOSITORY = DOCS.parent

project = "torchrl_herdt"
author = "the torchrl_herdt authors"
copyright = "the torchrl_herdt authors (MIT License)"
release = version = torchrl_herdt.__version__

extensions = [
    "myst_nb",  # MyST markdown (it brings myst-parser) and the executed tutorials
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.viewcode",
]
# No intersphinx: the torch / tensordict / torchrl inventories cannot be fetched from the build
# machines (no network beyond the package registries), and a failed fetch is a warning.

exclude_patterns = ["_build", "jupyter_execute", "**.ipynb_checkpoints", "api/_templates"]
templates_path = ["api/_templates"]

# ---- MyST: the markdown pages
myst_enable_extensions = ["colon_fence"]
myst_heading_anchors = 3  # a link to page.md#a-heading reaches that section

# ---- MyST-NB: the tutorials are executed on every build that reads them
nb_execution_mode = "force"
nb_execution_raise_on_error = False  # a failing cell is a warning (an error under -W) ...
nb_execution_show_tb = True  # ... whose log shows the traceback; --keep-going reports every failing page
nb_execution_timeout = 240  # seconds per cell
nb_merge_streams = True
nb_render_markdown_format = "myst"  # a Markdown output (the sweep's table) renders its table
# stderr is left out of the pages: what lands there is import-time notices of the libraries (tqdm
# without ipywidgets, ...), not the lesson. A failing cell is an error output, not stderr, and
# still fails the build; the recipe commands print their stderr with their stdout.
nb_output_stderr = "remove"

# ---- API reference
autosummary_generate = True  # stub pages under docs/api/generated/ (not committed)
autodoc_default_options = {"show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_typehints_description_target = "documented_params"
autodoc_preserve_defaults = True
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False

# ---- HTML
html_theme = "pydata_sphinx_theme"
html_title = "torchrl_herdt"
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "header_links_before_dropdown": 4,
}
# the top-level pages have no section to navigate: no empty left sidebar there
html_sidebars = {"*": [], "tutorials/*": []}

# The packages whose ``__all__`` the API reference covers, every name of each.
PUBLIC_MODULES = (
    "torchrl_herdt.data",
    "torchrl_herdt.envs",
    "torchrl_herdt.modules",
    "torchrl_herdt.objectives",
    "torchrl_herdt.transforms",
    "torchrl_herdt.trees",
    "torchrl_herdt.checkpoint",
    "torchrl_herdt.evaluation",
    "torchrl_herdt.goals",
    "torchrl_herdt.episodes",
)


def upstream_bases() -> set[str]:
    """The names of the public classes' bases outside the package (``Transform``, ``Module``, ...).

    A class's page lists what the package defines for it, its private bases' members included
    (``GoalOverrideTransform.freeze`` on ``CurriculumGoalTransform``'s page), and none of what
    it inherits from TorchRL, tensordict, torch or Python: autodoc's ``inherited-members``
    leaves out a member that one of these classes defines.
    """
    names = set()
    for module_name in PUBLIC_MODULES:
        module = importlib.import_module(module_name)
        for name in module.__all__:
            obj = getattr(module, name)
            if inspect.isclass(obj):
                names.update(c.__name__ for c in obj.__mro__ if not c.__module__.startswith("torchrl_herdt"))
    return names


def expected_public_names() -> list[str]:
    """Every name the API reference must document, as its documented (full) name.

    A name of ``torchrl_herdt.__all__`` is documented where one of :data:`PUBLIC_MODULES`
    exports the same object (``torchrl_herdt.DecisionTree`` as
    ``torchrl_herdt.trees.DecisionTree``), so that each object has one page.
    """
    names = []
    exported = {}
    for module_name in PUBLIC_MODULES:
        module = importlib.import_module(module_name)
        for name in module.__all__:
            names.append(f"{module_name}.{name}")
            exported.setdefault(id(getattr(module, name)), f"{module_name}.{name}")
    for name in torchrl_herdt.__all__:
        names.append(exported.get(id(getattr(torchrl_herdt, name)), f"torchrl_herdt.{name}"))
    return names


# the class pages' inherited-members (docs/api/_templates/autosummary/class.rst)
autosummary_context = {"upstream_bases": ", ".join(sorted(upstream_bases()))}


def check_public_names_documented(app, env) -> None:
    """Warns (an error under ``-W``) for each public name that no API page documents."""
    documented = set(env.get_domain("py").objects)
    for name in expected_public_names():
        if name not in documented:
            logging.getLogger(__name__).warning(
                "public name %s is not in the API reference: add it to a page under docs/api/", name
            )


def init_signature(app, what, name, obj, options, signature, return_annotation):
    """The constructor's parameters as a class's signature where a metaclass hides them.

    TorchRL's envs are built through a metaclass ``__call__(*args, **kwargs)``, which autodoc
    reads first; the parameters a user passes are ``__init__``'s (their types are in the
    docstring's description, as for every other signature here).
    """
    if what != "class" or signature != "(*args, **kwargs)" or "__init__" not in vars(obj):
        return None
    parameters = list(inspect.signature(obj.__init__).parameters.values())[1:]  # without self
    parameters = [p.replace(annotation=inspect.Parameter.empty) for p in parameters]
    return str(inspect.Signature(parameters)), return_annotation


def data_doc_from_defining_module(app, what, name, obj, options, lines) -> None:
    """Gives a re-exported constant the ``#:`` comment of the module that defines it.

    autodoc looks for a constant's doc comment in the module it is documented under
    (``torchrl_herdt.envs.GOAL_DISTRIBUTIONS``), which only imports it, and falls back to the
    docstring of the value's type (``tuple``'s); the comment sits in the module that assigns it
    (``torchrl_herdt.envs.fetch``). A constant without one gets no text rather than its type's.
    """
    if what != "data":
        return
    doc = "\n".join(lines).strip()
    if doc and doc != inspect.cleandoc(type(obj).__doc__ or "").strip():
        return  # its own documentation
    attr = name.rpartition(".")[2]
    for module_name, module in sorted(sys.modules.items()):
        if not module_name.startswith("torchrl_herdt.") or vars(module).get(attr) is not obj:
            continue
        comment = ModuleAnalyzer.for_module(module_name).find_attr_docs().get(("", attr))
        if comment:
            lines[:] = list(comment)
            return
    lines[:] = []


class RepositoryLinks(SphinxTransform):
    """Turns a link to a repository file outside ``docs/`` into a plain mention of that file.

    The pages under ``docs/`` link to ``../benchmarks/...`` so that they read well on the
    repository host. Those files are not part of the site (MyST would report a markdown file
    as an unknown document, and copy any other file in as a download), so the link text keeps
    its words and names the file: "the lever study, in ``benchmarks/studies/object-task-levers.md``".
    A link to a file that does not exist is left alone, for MyST to report.
    """

    default_priority = 500  # while reading: before the download collector registers a file

    def apply(self, **kwargs) -> None:
        for node in list(self.document.findall(lambda n: isinstance(n, (pending_xref, download_reference)))):
            if node.get("reftype") != "myst":
                continue
            if isinstance(node, pending_xref):  # a markdown file: MyST's target is its path less the suffix
                if node.get("refdomain") != "doc":
                    continue
                stem = Path(node["reftarget"])
                found = [stem.with_name(stem.name + suffix) for suffix in self.config.source_suffix]
                path = next((p for p in found if stem.is_absolute() and p.is_file()), None)
            else:  # any other file: relative to the page
                path = (DOCS / self.env.docname).parent / node["reftarget"]
            if path is None or not path.is_file():
                continue
            path = Path(os.path.normpath(path))
            if path.is_relative_to(DOCS) or not path.is_relative_to(REPOSITORY):
                continue
            mention = nodes.inline()
            mention += node.children
            mention += nodes.Text(", in ")
            mention += nodes.literal(text=path.relative_to(REPOSITORY).as_posix())
            node.replace_self(mention)


def setup(app):
    app.add_transform(RepositoryLinks)
    app.connect("autodoc-process-docstring", data_doc_from_defining_module)
    app.connect("autodoc-process-signature", init_signature)
    app.connect("env-check-consistency", check_public_names_documented)
