"""Compiled NLP functions for IPOPT (option ``jit``): C code by CasADi, compiled once.

CasADi evaluates SX functions in a virtual machine; compiled C is about 5x faster on
the NLP's Hessian and Jacobians. :func:`compiled_library` generates the C source of
the NLP's functions (the ones ``nlpsol`` calls: f, g, their gradients and Jacobian,
the Hessian of the Lagrangian), compiles it with the system's C compiler into a
shared library, and returns its path; ``nlpsol`` then loads the functions from it.

Compiling takes seconds (about 7 s for N = 3, M = 2, L = 3 and 20 s for L = 10 with
``-O1`` on the measured machine), so libraries are kept in a cache directory, named
by a hash of the source, the flags, the compiler and the CasADi version: the same
shape and options compile once per machine, and any change of the NLP gives a new
name. Writes are atomic (a temporary file renamed into place), so two processes
compiling the same NLP do not corrupt each other. Nothing is downloaded.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

#: compiler flags: -O1 makes code about as fast as -O2 and compiles faster
FLAGS = ("-O1", "-fPIC", "-shared")
#: give up on a compile that takes longer than this (s); the VM is used instead
COMPILE_TIMEOUT_S = 600.0


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/covert_nmpc/nlp``, else ``~/.cache/covert_nmpc/nlp``."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "covert_nmpc" / "nlp"


def nlp_source(solver: ca.Function) -> str:
    """C source of the functions ``solver`` (an nlpsol) evaluates, as one file."""
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator("nlp.c")
        cg.add(solver.oracle())
        for name in solver.get_function():
            cg.add(solver.get_function(name))
        cg.generate(tmp + os.sep)
        return Path(tmp, "nlp.c").read_text()


def compiled_library(solver: ca.Function, cache_dir: str) -> tuple[str | None, str]:
    """Path of the compiled library of ``solver``'s NLP (compiled now if not cached), and a note.

    Returns ``(None, reason)`` when there is no C compiler or the compile fails; the
    caller then keeps CasADi's virtual machine. ``cache_dir`` "" means
    :func:`default_cache_dir`.
    """
    compiler = shutil.which("gcc") or shutil.which("cc")
    if compiler is None:
        return None, "jit: no C compiler (gcc or cc) on PATH, NLP evaluated by CasADi's virtual machine"
    source = nlp_source(solver)
    key = hashlib.sha256("\n".join([source, " ".join(FLAGS), compiler, ca.CasadiMeta.version()]).encode()).hexdigest()[:20]
    directory = Path(cache_dir) if cache_dir else default_cache_dir()
    library = directory / f"nmpc_{key}.so"
    if library.exists():
        return str(library), ""
    try:
        directory.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=directory) as tmp:
            c_file, so_file = Path(tmp, "nlp.c"), Path(tmp, "nlp.so")
            c_file.write_text(source)
            subprocess.run([compiler, *FLAGS, str(c_file), "-o", str(so_file), "-lm"], check=True, capture_output=True, timeout=COMPILE_TIMEOUT_S)
            os.replace(so_file, library)
    except (OSError, subprocess.SubprocessError) as err:
        detail = err.stderr.decode(errors="replace").strip().splitlines()[-1:] if isinstance(err, subprocess.CalledProcessError) and err.stderr else [str(err)]
        return None, f"jit: compile failed ({' '.join(detail)}), NLP evaluated by CasADi's virtual machine"
    return str(library), ""
