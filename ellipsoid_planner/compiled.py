"""
CasADi functions compiled to C with gcc and cached on disk (``jit``): the SCP's derivatives.

CasADi's virtual machine evaluates an SX function instruction by instruction; the same
function as generated C (``CodeGenerator``) compiled with ``-O1`` runs the same operations in
the same order, so its results are the same bits (checked on the Map-5 replay: the SCP's
forces identical) and it is faster. Compiling takes seconds, so each function's library is
kept in ``cache_dir`` under the SHA-256 of its source, the flags and the casadi version: a
function of the same shape (the same NLP) is compiled once per machine, at the first planner
that needs it, and loaded (milliseconds) after that. Anything that fails (no compiler, a
compile or load error, an unwritable cache) returns the function as it was, uncompiled: jit
is a speed knob, never a failure.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path
import subprocess
import tempfile

import casadi as ca

FLAGS = ('-O1', '-shared', '-fPIC')   # -O1: casadi's own jit default; no -ffast-math (bits)
DEFAULT_CACHE = '~/.cache/ellipsoid_nav/jit'


def compiled(function: ca.Function, compiler: str = 'gcc', cache_dir: str = DEFAULT_CACHE
             ) -> ca.Function:
    """
    Return ``function`` compiled with ``compiler`` (cached in ``cache_dir``), or as it was.

    :param function: an SX or MX casadi Function with no free variables.
    :param compiler: the C compiler command (``gcc``, ``cc``, a path).
    :param cache_dir: where the libraries are kept (``~`` expanded; created when missing).
    """
    for fresh in (False, True):     # a cached library that does not load is built anew
        try:
            library = _library(function, compiler, Path(cache_dir).expanduser(), fresh)
            return ca.external(function.name(), str(library))
        except (OSError, RuntimeError, subprocess.SubprocessError):
            continue
    return function


def source_code(function: ca.Function) -> str:
    """Return the C source of ``function`` as casadi's code generator writes it."""
    generator = ca.CodeGenerator(f'{function.name()}.c', {'with_header': False})
    generator.add(function)
    return generator.dump()


def _library(function: ca.Function, compiler: str, cache_dir: Path, fresh: bool = False
             ) -> Path:
    """
    Return the cached library of ``function``, compiling it first when it is not there.

    ``fresh``: compile even when a library is cached (a truncated or corrupt one, which
    passes ``exists()`` but does not load, is replaced instead of disabling jit for good).
    """
    source = source_code(function)
    key = hashlib.sha256('\n'.join([source, compiler, *FLAGS, ca.__version__]).encode())
    library = cache_dir / f'{function.name()}_{key.hexdigest()[:20]}.so'
    if library.exists() and not fresh:
        return library
    cache_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=cache_dir) as scratch:
        c_file = Path(scratch) / f'{function.name()}.c'
        c_file.write_text(source)
        built = Path(scratch) / library.name
        subprocess.run([compiler, *FLAGS, str(c_file), '-o', str(built)], check=True,
                       capture_output=True, timeout=600)
        os.replace(built, library)      # atomic: a planner never loads half a library
    return library
