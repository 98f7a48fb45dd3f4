"""Build and check the compiled code shipped in the package (``servovalve/_compiled``).

A fresh install meets an empty compile cache, and numba spends seconds per kernel typing and
lowering it. The package therefore ships the compiled code of the commands a new user runs first
(``servovalve demo``, one ``simulate`` of every model, both schemes of HF, and the README's
``params``, ``rig`` and ``compare`` of a valve from its data sheet): numba's own cache
files, compiled for numba's generic CPU of the target triple (``NUMBA_CPU_NAME=generic``: any
CPU of that triple runs them) and stored per module under the same source stamp the user cache
uses (:func:`servovalve._jit.source_stamp`). :mod:`servovalve._jit` reads them when the user
cache has no code for a function: a tree whose sources or versions differ has other stamps, so
it never meets them and compiles as before. Generic code gives the same bits as code compiled for
the host (IEEE operations without fast-math flags; no contraction into FMA).

Regenerate after an edit to any module a kernel imports (``tests/test_shipped.py`` fails, naming
this command, until then)::

    python -m servovalve._shipped          # rebuild servovalve/_compiled
    python -m servovalve._shipped --check  # exit status 1 (and why) when it is stale

The build runs the commands in a child process with an empty cache folder, then replaces the
folder atomically. ``manifest.json`` records the versions, the target and, per module, the stamp
and the stamp of its sources alone (the versions left out), so a check on other versions can
still tell stale sources from versions the shipped code does not serve.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from . import _jit

__all__ = ["build", "check", "manifest"]

#: What the build runs (in a child process): every model's first ``simulate``, the demo and
#: the README's three commands for a valve of its four-line data sheet.
_CHILD = r"""
import sys, warnings
from pathlib import Path
warnings.simplefilter("ignore")
from servovalve.bench import default_scenario, simulate
from servovalve.valves import parse_models
sc = default_scenario()
short = sc.updated(numerics={"t_end": 20 * sc.numerics.dt})
for m in parse_models("all"):
    simulate(m, short)
simulate("HF", short, scheme="newton")
from servovalve.cli import main
out = Path(sys.argv[1])
main(["demo", "--out", str(out / "demo")], standalone_mode=False)
sheet = out / "my_valve.toml"
sheet.write_text('rated_current = "15 mA"\nrated_flow = "19 L/min"\n'
                 'null_leakage = "0.45 L/min"\nf_90deg = "160 Hz"\n')
for cmd in (["params"], ["rig", "--model", "SQ", "--out", str(out / "rig")],
            ["compare", "--out", str(out / "cmp")]):
    main([*cmd, "--datasheet", str(sheet)], standalone_mode=False)
"""


def manifest() -> dict | None:
    """The shipped code's manifest, or None when the package ships none."""
    try:
        return json.loads((_jit.shipped_root() / "manifest.json").read_text())
    except (OSError, ValueError):
        return None


def _copy_overloads(src: Path, dst: Path) -> int:
    """Copy the cache files of stamp folder ``src`` to ``dst``, less the overloads whose
    signature holds a literal (compiled only from inside another kernel, e.g. ``run_chunk``
    for an entry point, whose shipped code already contains it); returns the overloads kept."""
    from numba.core import caching, types

    kept = 0
    for index in sorted(src.glob("*.nbi")):
        base = index.name[: -len(".nbi")]
        overloads = caching.IndexDataCacheFile(str(src), base, src.name)._load_index()
        keep = {k: v for k, v in overloads.items()
                if not any(isinstance(a, types.Literal) for a in getattr(k[0], "args", k[0]))}
        if not keep:
            continue
        dst.mkdir(parents=True, exist_ok=True)
        caching.IndexDataCacheFile(str(dst), base, src.name)._save_index(keep)
        for name in keep.values():
            shutil.copy2(src / name, dst / name)
        kept += len(keep)
    return kept


def build(out: Path | None = None) -> dict:
    """Compile the shipped code from the package's sources into ``out`` (default the package's
    ``_compiled`` folder, replaced) and return its manifest."""
    out = Path(out) if out is not None else _jit.shipped_root()
    with tempfile.TemporaryDirectory() as tmp:
        cache = Path(tmp) / "cache"
        env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), NUMBA_CPU_NAME=_jit.SHIPPED_CPU,
                   NUMBA_CPU_FEATURES="", SERVOVALVE_SHIPPED="0", MPLBACKEND="Agg",
                   SERVOVALVE_COMPILE_WORKERS="1")
        env["PYTHONPATH"] = os.pathsep.join(
            [str(_jit._PKG.parent), *filter(None, [os.environ.get("PYTHONPATH")])])
        subprocess.run([sys.executable, "-c", _CHILD, str(Path(tmp) / "out")], env=env,
                       check=True, cwd=tmp)
        root = cache / _jit._NAME
        stage = Path(tempfile.mkdtemp(dir=out.parent, prefix=out.name + ".tmp"))
        modules = {}
        for d in sorted(p for p in root.iterdir() if p.is_dir()):
            for stamp in d.iterdir():
                if _copy_overloads(stamp, stage / d.name / stamp.name):
                    modules[d.name] = {"stamp": stamp.name,
                                       "sources": _jit.source_stamp(d.name, versions="")}
        import llvmlite.binding as ll

        man = {"versions": _jit._VERSIONS, "triple": ll.get_process_triple(),
               "cpu": _jit.SHIPPED_CPU, "modules": modules}
        (stage / "manifest.json").write_text(json.dumps(man, indent=1, sort_keys=True) + "\n")
    old = out.with_name(out.name + ".old")
    shutil.rmtree(old, ignore_errors=True)
    if out.exists():
        os.replace(out, old)
    os.replace(stage, out)
    shutil.rmtree(old, ignore_errors=True)
    return man


def check() -> list[str]:
    """Why the shipped code does not match the package's sources (empty: it does)."""
    man = manifest()
    if man is None:
        return ["the package ships no compiled code (servovalve/_compiled/manifest.json)"]
    why = []
    for mod, m in sorted(man["modules"].items()):
        if _jit._module_file(mod, _jit._PKG) is None:
            why.append(f"{mod}: no such module")
        elif m["sources"] != _jit.source_stamp(mod, versions=""):
            why.append(f"{mod}: its sources changed since the shipped code was compiled")
        elif man["versions"] == _jit._VERSIONS and m["stamp"] != _jit.source_stamp(mod):
            why.append(f"{mod}: stamp {m['stamp']} != {_jit.source_stamp(mod)}")
    return why


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv == ["--check"]:
        why = check()
        for w in why:
            print(w, file=sys.stderr)
        if why:
            print("stale: regenerate with `python -m servovalve._shipped`", file=sys.stderr)
        return 1 if why else 0
    if argv:
        print(__doc__, file=sys.stderr)
        return 2
    man = build()
    print(f"shipped code of {len(man['modules'])} modules for {man['triple']} "
          f"({man['cpu']} CPU) in {_jit.shipped_root()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
