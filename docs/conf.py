"""Sphinx configuration of the servovalve documentation site.

Build (warnings are errors; see docs/development.md, "Documentation site")::

    python -m sphinx -W --keep-going -n -b html docs docs/_build/html

The Markdown pages in this folder are the same files the forge shows; MyST reads them as they
are. The API reference is generated from the numpydoc docstrings, and the gallery
(``examples/gallery``) runs at build time.
"""

from __future__ import annotations

import builtins
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# the tree being documented, also when it is not installed (a fresh clone)
sys.path.insert(0, str(ROOT / "src"))
os.environ.setdefault("MPLBACKEND", "Agg")

import servovalve  # noqa: E402

project = "servovalve"
author = "servovalve developers"
copyright = "servovalve developers, MIT licence"  # noqa: A001
release = version = servovalve.__version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "numpydoc",
    "sphinx.ext.mathjax",
    "sphinx_gallery.gen_gallery",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "gallery/*.ipynb", "gallery/*.py", "gallery/*.zip",
                    "gallery/*.md5", "gallery/*.json", "gallery/*.pickle"]

# ---- MyST: the forge's Markdown, with GitHub-style heading anchors so that the pages' links
# (``theory.md#8-the-default-scenario``) resolve here as they do on the forge
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 6

# ---- cross-references: every reference to a servovalve object must resolve (nitpicky, -n).
# Names outside the project (numpy, pandas, typing, ...) are not documented here, so their
# references are left unchecked rather than failing the build.
nitpicky = True
nitpick_ignore_regex = [(r"py:.*", r"^(?!servovalve\.)\w+\..*$"),    # numpy.ndarray, pd.DataFrame
                        (r"py:.*", "^(" + "|".join(dir(builtins)) + ")$"),
                        (r"py:.*", r"^(Path|Any|Callable|Iterable|Iterator|Sequence|Mapping)$"),
                        (r"py:.*", r".*\[.*")]                      # a split ``dict[str, ...]``

# ---- API reference from the docstrings
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_default_options = {"members": True}
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
numpydoc_validation_checks: set[str] = set()


def _escape_bars(app, what, name, obj, options, lines: list[str]) -> None:
    """The docstrings write absolute values as |x| and unions as ``a | b``, which reST would read
    as substitutions: escape every bar outside literals and tables."""
    import re

    for i, line in enumerate(lines):
        if line.lstrip().startswith(("|", "+")):
            continue
        parts = re.split(r"(``.*?``)", line)
        lines[i] = "".join(p if p.startswith("``") else p.replace("|", r"\|") for p in parts)


def _public_target(app, env, node, contnode):
    """Resolve a reference to an object's defining module (``servovalve.rig.core.run_rig``, as a
    type annotation or a docstring names it) to the page that documents it under its public
    path (``servovalve.rig.run_rig``): drop inner module parts until a documented name is met."""
    import re

    from docutils import nodes

    target = node.get("reftarget", "")
    if node.get("refdomain") != "py":
        return None
    if any(re.fullmatch(pattern, target) for _, pattern in nitpick_ignore_regex):
        # outside the project (no inventory is read): plain code, as it would be without -n
        return nodes.literal(text=contnode.astext())
    domain = env.get_domain("py")
    if "." not in target:
        # a bare name (an annotation, a docstring's :data:`NAME`): the one object of that name
        hits = [k for k, entry in domain.objects.items() if k.startswith("servovalve.")
                and k.rsplit(".", 1)[-1] == target and not entry.aliased]
        here = [k for k in hits if k.startswith((node.get("py:module") or "-") + ".")]
        if len(hits) == 1 or len(here) == 1:
            return domain.resolve_xref(env, node["refdoc"], app.builder, node["reftype"],
                                       (here or hits)[0], node, contnode)
        # defined in an inner module or on the class the docstring belongs to
        import sys as _sys

        owners = [m for m in _sys.modules if m.startswith("servovalve")]
        if node.get("py:class"):
            owners.insert(0, f"{node.get('py:module')}.{node.get('py:class')}")
        for owner in owners:
            if (lit := _inner(node, f"{owner}.{target}", contnode)) is not None:
                return lit
        return None
    if not target.startswith("servovalve."):
        return None
    parts = target.split(".")
    for cut in range(len(parts) - 2, 0, -1):
        for drop in range(1, len(parts) - cut):
            cand = ".".join(parts[:cut] + parts[cut + drop:])
            if cand in domain.objects:
                node["reftarget"] = cand
                return domain.resolve_xref(env, node["refdoc"], app.builder, node["reftype"],
                                           cand, node, contnode)
    return _inner(node, target, contnode)


def _inner(node, path: str, contnode):
    """A reference to an inner part of the package that has no page of its own (a submodule
    such as ``servovalve.study.store``, a module constant): shown as code, not as a link, when
    that object exists. A name that exists nowhere (a typo, a rename) stays unresolved and fails
    the build."""
    import importlib

    from docutils import nodes

    parts = path.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        try:
            for attr in parts[i:]:
                obj = getattr(obj, attr)
        except AttributeError:
            return None
        return nodes.literal(text=contnode.astext())
    return None


def _factory_defaults(app, what, name, obj, options, signature, return_annotation):
    """A dataclass field with a default factory shows ``<factory>`` as its default, which is not
    Python: the signature would then be shown unparsed (``~numpy.ndarray``, no links)."""
    if signature and "<factory>" in signature:
        signature = signature.replace("<factory>", "...")
    return signature, return_annotation


def setup(app):
    app.connect("autodoc-process-docstring", _escape_bars)
    app.connect("autodoc-process-signature", _factory_defaults)
    app.connect("missing-reference", _public_target)

# ---- the example gallery: every example runs at build time and its figures are shown
sphinx_gallery_conf = {
    "examples_dirs": str(ROOT / "examples" / "gallery"),
    "gallery_dirs": "gallery",
    "filename_pattern": r"/plot_",
    "download_all_examples": False,
    "remove_config_comments": True,
    "abort_on_example_error": True,
    "only_warn_on_example_error": False,
    "matplotlib_animations": False,
    "image_scrapers": ("matplotlib",),
    "within_subsection_order": "FileNameSortKey",
    "show_memory": False,
}

# ---- HTML
html_theme = "furo"
html_title = f"servovalve {release}"
html_static_path: list[str] = []
html_show_sourcelink = False


# ---- the API reference pages, written from the modules' ``__all__`` at every build (docs/api/
# is generated, not kept in git), so that a name added to a module's public list gets its entry
# without editing the site. Each name is documented once, in the first module below that lists
# it and defines it (a package that re-exports a name points to its home).
API_MODULES = {
    "servovalve.valves": "valve models: registry and valve objects",
    "servovalve.valves.gains": "gains of the simplified models from the HF valve",
    "servovalve.params": "parameter tables",
    "servovalve.bench": "the EHA test bench",
    "servovalve.characteristics": "steady characteristics",
    "servovalve.compare": "models against a reference",
    "servovalve.batch": "batch runs",
    "servovalve.features": "features of a run",
    "servovalve.faults": "fault modes",
    "servovalve.study": "resumable studies",
    "servovalve.datasheet": "valves from data sheets",
    "servovalve.fluids": "named fluids over temperature and pressure",
    "servovalve.rig": "the virtual test stand",
    "servovalve.linear": "linearisation",
    "servovalve.identify": "fitting a model to measurements",
    "servovalve.diagnose": "fault diagnosis of a record",
    "servovalve.model": "the sample-by-sample model",
    "servovalve.progpy_adapter": "progpy adapter",
    "servovalve.fmi": "FMI export",
    "servovalve.native": "native code: C and the native FMU",
    "servovalve.units": "units and quantities",
    "servovalve.plotting": "figures",
    "servovalve.io": "output files",
    "servovalve.formulations": "formulations (the extension API)",
}

# types that public functions return or take, defined in an inner module that has no page of
# its own: documented on their package's page under their defining path
API_EXTRA = {
    "servovalve.rig": ["servovalve.rig.limits.Limit", "servovalve.rig.limits.LimitCheck",
                       "servovalve.rig.procedures.Quantity"],
    "servovalve.progpy_adapter": ["servovalve.progpy_adapter.Tracked"],
}


def _public(module: str) -> list[str]:
    import importlib

    return list(importlib.import_module(module).__all__)


def api_homes() -> dict[str, str]:
    """``module.name`` of every public name -> the module whose page documents it."""
    import importlib

    homes: dict[str, str] = {}
    for module in API_MODULES:
        for name in _public(module):
            obj = getattr(importlib.import_module(module), name)
            own = getattr(obj, "__module__", None) or ""
            # the defining package's page, else the first page that lists the name
            defining = [m for m in API_MODULES if name in _public(m)
                        and (own == m or own.startswith(m + "."))]
            homes[f"{module}.{name}"] = max(defining, key=len) if defining else module
    return homes


def _write(path: Path, text: str) -> None:
    # unchanged pages are left alone so that an incremental build rereads nothing
    if not path.is_file() or path.read_text() != text:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(text)
        tmp.replace(path)


def _kind(obj) -> str:
    return "class" if isinstance(obj, type) else "func" if callable(obj) else "obj"


def write_api_pages(app=None) -> None:
    import importlib

    api = Path(__file__).resolve().parent / "api"
    homes = api_homes()
    for module, title in API_MODULES.items():
        own = [n for n in _public(module) if homes[f"{module}.{n}"] == module]
        others = [n for n in _public(module) if n not in own]
        head = f"``{module}``: {title}"
        # one directive per name: autodoc's member discovery misses a package's lazy names
        mod = importlib.import_module(module)
        text = f"{head}\n{'=' * len(head)}\n\n.. automodule:: {module}\n   :no-members:\n"
        directive = {"class": "autoclass", "func": "autofunction", "obj": "autodata"}
        for n in own:
            obj = getattr(mod, n)
            text += f"\n.. {directive[_kind(obj)]}:: {module}.{n}\n"
            if _kind(obj) == "obj" and len(repr(obj)) > 100:
                # a registry or table: its repr is a wall of text; its docs say what it holds
                text += "   :no-value:\n"
        for path in API_EXTRA.get(module, []):
            text += f"\n.. autoclass:: {path}\n"
        if others:
            text += "\nAlso exported here:\n\n" + "\n".join(
                f"* :py:{_kind(getattr(mod, n))}:`{module}.{n} <{homes[f'{module}.{n}']}.{n}>`"
                for n in others) + "\n"
        _write(api / f"{module}.rst", text)
    top = []
    for name in servovalve.__all__:
        home = next(h for key, h in homes.items() if key.endswith("." + name)
                    and name in _public(h) and homes.get(f"{h}.{name}") == h)
        top.append(f"* :py:{_kind(getattr(servovalve, name))}:`servovalve.{name} "
                   f"<{home}.{name}>` ({home})")
    _write(api / "servovalve.rst", """``servovalve``: the top-level names
===================================

.. py:module:: servovalve

``import servovalve`` stays light: the parameter classes and the valve registry are imported at
once, everything else (bench, batch, faults, studies, rig, linearisation, fitting) on first use.
Each name is documented on the page of the module that defines it.

""" + "\n".join(top) + "\n")
    toc = "\n".join(f"   {m}" for m in API_MODULES)
    _write(api / "index.rst", f"""API reference
=============

Every public function and class of :mod:`servovalve`, generated from its docstrings (numpydoc;
SI units in brackets). The names ``servovalve`` exports at the top level are listed on
:doc:`servovalve`; each is documented in the module that defines it.

.. toctree::
   :maxdepth: 1

   servovalve
{toc}
""")


write_api_pages()
