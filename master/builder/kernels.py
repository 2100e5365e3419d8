"""Compile a package's ``kernels.py`` ahead of time with numba.pycc, for the FMUs (build side).

:mod:`fmu_support.compiled` describes the scheme. :func:`extension` returns the file name
and bytes of the extension module ``_compiled`` built from one package's ``kernels.py``
(every function its ``EXPORTS`` names, with that signature, and ``source_hash()``):

- the one installed next to ``kernels.py`` (a wheel built after ``python -m master.builder.kernels
  --in-place`` carries them) when it imports here and was compiled from that source; else
- one compiled in a child process (``python -m master.builder.kernels KERNELS OUT``) for the
  generic CPU of the platform, so that an FMU runs on any machine of that platform,
  cached per (source, Python, numba, this file) in the ``native`` cache, next to the FMI
  library (:mod:`master.cache`, :mod:`master.builder.native`); else
- None when numba is not installed (one line says so: the FMUs run the Python form; the
  ``fast`` extra installs numba).

``CABLE_COSIM_KERNELS=python`` at build time builds FMUs without the extension.
"""
from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import importlib.util
import inspect
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path
from types import ModuleType

from fmu_support.compiled import ENV, EXTENSION, source_hash

from ..cache import cache_dir
from .native import warn_once

NO_NUMBA = ("cable-cosim: numba is not installed; the FMUs run their kernels in Python "
            "(pip install 'cable-cosim[fast]' for the compiled kernels)")


def numba_version() -> str | None:
    try:
        return importlib.metadata.version("numba")
    except importlib.metadata.PackageNotFoundError:
        return None


def file_name() -> str:
    """The extension's file name for this interpreter: ``_compiled.cpython-311-x86_64-linux-gnu.so``."""
    return EXTENSION + str(sysconfig.get_config_var("EXT_SUFFIX"))


def _key(source: bytes, numba: str) -> str:
    h = hashlib.sha256(source)
    for part in (sys.version.encode(), numba.encode(), Path(__file__).read_bytes()):
        h.update(part)
        h.update(b"\0")
    return h.hexdigest()[:20]


def extension(kernels: Path | str) -> tuple[str, bytes] | None:
    """(file name, bytes) of the compiled extension of the module file ``kernels``, or None."""
    if os.environ.get(ENV) == "python":
        return None
    kernels = Path(kernels).resolve()
    path = shipped(kernels) or _compiled(kernels, cache_dir("native"))
    return None if path is None else (file_name(), path.read_bytes())


def import_built(kernels: Path | str, folder: Path | str) -> ModuleType | None:
    """The extension :func:`extension` gives for ``kernels``, written into ``folder`` and imported
    privately (for benchmarks and tests that run the compiled form in this process), or None."""
    built = extension(kernels)
    if built is None:
        return None
    package = Path(kernels).resolve().parent.name
    path = Path(folder) / package / built[0]  # one folder per package: a library path is loaded once
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(built[1])
    spec = importlib.util.spec_from_file_location(f"{package}_built.{EXTENSION}", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def shipped(kernels: Path) -> Path | None:
    """The extension installed next to ``kernels`` if it imports here and was compiled from it, else None."""
    path = kernels.parent / file_name()
    if not path.is_file():
        return None
    try:
        spec = importlib.util.spec_from_file_location(f"cable_cosim_shipped_{kernels.parent.name}.{EXTENSION}", path)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        fits = module.source_hash() == source_hash(kernels.read_bytes())
    except Exception:
        return None
    return path if fits else None


def digest(kernels: Path | str) -> str:
    """What an FMU's build stamp records of its kernels: the extension's identity, or "python"."""
    if os.environ.get(ENV) == "python":
        return "python"
    kernels = Path(kernels)
    found = shipped(kernels.resolve())
    if found is not None:
        return "shipped " + hashlib.sha256(found.read_bytes()).hexdigest()[:20]
    numba = numba_version()
    return "python" if numba is None else _key(kernels.read_bytes(), numba)


def is_cached(kernels: Path | str) -> bool:
    """Whether :func:`extension` of ``kernels`` has nothing to compile (shipped, cached, or not compiled at all)."""
    kernels = Path(kernels).resolve()
    numba = numba_version()
    if os.environ.get(ENV) == "python" or numba is None or shipped(kernels) is not None:
        return True
    return _target(kernels, cache_dir("native"), numba).is_file()


def _target(kernels: Path, cache: Path, numba: str) -> Path:
    return cache / f"kernels-{kernels.parent.name}-{_key(kernels.read_bytes(), numba)}" / file_name()


@functools.cache
def _compiled(kernels: Path, cache: Path) -> Path | None:
    numba = numba_version()
    if numba is None:
        warn_once(NO_NUMBA)
        return None
    target = _target(kernels, cache, numba)
    if target.is_file():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".kernels-", dir=target.parent) as tmp:
        proc = subprocess.run([sys.executable, "-m", "master.builder.kernels", str(kernels), tmp],
                              capture_output=True, text=True, timeout=900,
                              cwd=Path(__file__).resolve().parents[2])
        built = Path(tmp) / file_name()
        if proc.returncode != 0 or not built.is_file():
            lines = (proc.stderr or proc.stdout).strip().splitlines()
            warn_once(f"cable-cosim: compiling {kernels} with numba failed ({lines[-1] if lines else 'no output'});"
                         " the FMUs run their kernels in Python")
            return None
        os.replace(built, target)
    return target


def compile_kernels(kernels: Path, out_dir: Path) -> Path:
    """Compile ``kernels`` (a module file) into ``out_dir``/:func:`file_name`; runs in the child process."""
    import warnings

    import numba
    from numba.pycc import CC

    spec = importlib.util.spec_from_file_location("cable_cosim_kernels", kernels)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    functions = {n: f for n, f in vars(module).items()
                 if inspect.isfunction(f) and f.__module__ == module.__name__}
    for name, f in functions.items():  # the exported functions call the others compiled
        setattr(module, name, numba.njit(f))
    cc = CC(EXTENSION)
    cc.output_dir = str(out_dir)
    cc.verbose = False
    for name, signature in module.EXPORTS.items():
        cc.export(name, signature)(functions[name])
    namespace: dict = {}
    exec(f"def source_hash():\n    return {source_hash(kernels.read_bytes())}\n", namespace)
    cc.export("source_hash", "i8()")(namespace["source_hash"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cc.compile()
    return out_dir / file_name()


def main(argv: list[str]) -> int:
    """``KERNELS OUT``: compile one module into OUT; ``--in-place``: every package's kernels.py next to it."""
    if argv == ["--in-place"]:
        from .layout import KERNELS, PROJECT_PACKAGES

        for folder in PROJECT_PACKAGES.values():
            if (folder / KERNELS).is_file():
                built = _compiled((folder / KERNELS).resolve(), cache_dir("native"))
                if built is None:
                    return 1
                shutil.copyfile(built, folder / file_name())
                print(f"wrote {folder / file_name()}")
        return 0
    if len(argv) != 2:
        print("usage: python -m master.builder.kernels KERNELS OUT | --in-place", file=sys.stderr)
        return 2
    compile_kernels(Path(argv[0]), Path(argv[1]))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
