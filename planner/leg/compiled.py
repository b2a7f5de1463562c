"""The leg NLP's functions compiled to C and cached on disk, as CasADi's code generation does.

CasADi evaluates a symbolic NLP in its virtual machine; the same functions generated as C and
compiled run the solve about twice as fast here (fig7 leg: 0.33 -> 0.20 s, the Lagrangian Hessian
3x faster; ``bench/bench_legs.py`` prints both). Compiling takes seconds (gcc -O1: about 5 s for a
two-radar leg), so the library is cached under a name that hashes the generated source: a shape is
compiled once per machine and a changed model (new weights, new CasADi) gets a new library.

Where no C compiler is found, compilation fails or ``LOWOBS_NLP_COMPILE=off``, the solver falls
back to the virtual machine: slower, same mathematics (results agree to IPOPT's tolerance, not
bit for bit, since the operations round differently).

Inside :func:`compiling_in_background` (a live re-plan, which has a handover to meet), a shape
not yet in the cache is compiled in a thread of its own and this solve runs in the virtual
machine: the first four-radar re-plan of a flight once waited 7 s + 22 s for two compiles and
came after its handover (``bench/bench_live.py``, the library files' times).

The environment (``LOWOBS_NLP_COMPILE``, ``LOWOBS_NLP_CACHE``, ``CC``) is read through
:class:`planner.settings.PlannerSettings`.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import logging
import os
import platform
import shutil
import subprocess
import tempfile
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import casadi as ca

from planner.settings import PlannerSettings

log = logging.getLogger(__name__)

#: -O1 runs within a few percent of -O2 on these functions and compiles in about half the time.
COMPILE_FLAGS = ("-O1", "-fPIC", "-shared")
#: A compile that takes longer than this is abandoned (the virtual machine is used instead).
COMPILE_TIMEOUT_S = 300.0


def compiler(settings: PlannerSettings | None = None) -> str | None:
    """Path of the C compiler (``CC``, default ``cc``), or None when none is installed."""
    return shutil.which((settings or PlannerSettings()).cc)


@dataclass(frozen=True)
class CompiledNlp:
    """Outcome of :func:`compile_nlp`.

    Attributes
    ----------
    library
        The shared library, to pass to ``casadi.nlpsol(name, "ipopt", str(library), options)``;
        None when the virtual machine must evaluate the NLP (see ``status``).
    status
        ``compiled`` (this call compiled it), ``cached`` (found on disk), ``compiling`` (in a
        background thread, to ``pending``), ``off``, ``no compiler`` or ``failed: <reason>``.
    generate_s, compile_s
        Wall time of writing the C source and of compiling it (0 when cached).
    pending
        The library a background compile is writing (None unless ``compiling``).
    """

    library: Path | None
    status: str
    generate_s: float = 0.0
    compile_s: float = 0.0
    pending: Path | None = None


_background = {"users": 0}
_background_lock = threading.Lock()
#: Libraries being compiled in background threads (one thread per library).
_compiling: set[Path] = set()


@contextlib.contextmanager
def compiling_in_background() -> Iterator[None]:
    """Within this block, :func:`compile_nlp` never waits for the compiler.

    A shape not yet cached is compiled in a background thread (every thread of the process is
    affected while any such block runs: a leg's starts are solved in threads of their own).
    """
    with _background_lock:
        _background["users"] += 1
    try:
        yield
    finally:
        with _background_lock:
            _background["users"] -= 1


def _in_background() -> bool:
    with _background_lock:
        return _background["users"] > 0


def compile_nlp(
    nlp: dict[str, Any], name: str, settings: PlannerSettings | None = None
) -> CompiledNlp:
    """Return a shared library with the NLP's functions for ``nlpsol``, compiling it if needed.

    Parameters
    ----------
    nlp
        The ``{"x", "p", "f", "g"}`` dictionary of MX expressions that ``casadi.nlpsol`` takes.
    name
        Readable part of the library's file name, a C identifier (the rest is the source's hash).
    settings
        The compiler, the cache and whether to compile; read from the environment when None.

    Returns
    -------
    CompiledNlp
        The library or, when none can be had, why (a failure is also logged).
    """
    return compile_nlps([(nlp, name)], settings)[0]


def compile_nlps(
    nlps: list[tuple[dict[str, Any], str]], settings: PlannerSettings | None = None, jobs: int = 1
) -> list[CompiledNlp]:
    """:func:`compile_nlp` of each ``(nlp, name)``, up to ``jobs`` compilers running at once.

    The sources are written here, one after another (CasADi's graphs are not for several
    threads at once); gcc, most of the time (a two-radar fig9 shape: the source written in
    0.4 s, compiled in 13.5 s), runs in processes of its own.
    """
    # Read at each build: a changed environment takes effect.
    settings = settings if settings is not None else PlannerSettings()
    if settings.nlp_compile == "off":
        return [CompiledNlp(None, "off") for _ in nlps]
    cc = compiler(settings)
    outcomes: dict[int, CompiledNlp] = {}
    todo: list[tuple[int, Path, Path, float]] = []  # (index, source, library, generate_s)
    with tempfile.TemporaryDirectory(prefix="lowobs-nlp-") as scratch:
        for i, (nlp, name) in enumerate(nlps):
            t0 = time.perf_counter()
            folder = Path(scratch) / str(i)
            folder.mkdir()
            source = _generate(nlp, name, folder)
            # What the library depends on: the source, how it is compiled, for which machine (a
            # library built elsewhere, e.g. in a container's build stage, is found by this name).
            stamp = " ".join([*COMPILE_FLAGS, ca.CasadiMeta.version(), platform.machine()])
            digest = hashlib.sha256(source.read_bytes() + stamp.encode()).hexdigest()[:20]
            library = settings.nlp_cache_dir / f"{name}-{digest}.so"
            generate_s = time.perf_counter() - t0
            found = _without_compiling_here(cc, source, library, generate_s)
            if found is not None:
                outcomes[i] = found
            else:
                todo.append((i, source, library, generate_s))
        if todo:
            assert cc is not None  # _without_compiling_here answers where there is none

            def run(item: tuple[int, Path, Path, float]) -> CompiledNlp:
                _, source, library, generate_s = item
                return replace(_compile(cc, source, library), generate_s=generate_s)

            with ThreadPoolExecutor(max(1, min(jobs, len(todo)))) as pool:
                for (i, *_), compiled in zip(todo, pool.map(run, todo), strict=True):
                    outcomes[i] = compiled
    return [outcomes[i] for i in range(len(nlps))]


def _without_compiling_here(
    cc: str | None, source: Path, library: Path, generate_s: float
) -> CompiledNlp | None:
    """Return the outcome where no compiler is to run in this call, else None (compile it).

    Cached; no compiler; no cache directory; or, inside :func:`compiling_in_background`,
    handed to a background thread.
    """
    if library.exists():
        return CompiledNlp(library, "cached", generate_s)
    if cc is None:
        log.info("%s: not in %s and no C compiler: solving in CasADi's virtual machine",
                 library.name, library.parent)  # fmt: skip
        return CompiledNlp(None, "no compiler", generate_s)
    try:
        library.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        return _failed(f"cache directory {library.parent}: {error}")
    if _in_background():
        _start_background_compile(cc, source, library)
        return CompiledNlp(None, "compiling", generate_s, pending=library)
    return None


def _compile(cc: str, source: Path, library: Path) -> CompiledNlp:
    """Compile ``source`` to ``library`` (or find it there, compiled by another process)."""
    # One process compiles a library, others wait for it (a service's workers may meet the
    # same shape); different libraries compile at once (one lock for the whole cache held each
    # gcc back until the one before had finished).
    with _locked(library.parent / f".{library.name}.lock"):
        if library.exists():
            return CompiledNlp(library, "cached")
        partial = library.parent / f".{library.name}.{os.getpid()}.{threading.get_ident()}.tmp"
        t0 = time.perf_counter()
        try:
            subprocess.run(
                [cc, *COMPILE_FLAGS, str(source), "-o", str(partial)],
                check=True,
                capture_output=True,
                timeout=COMPILE_TIMEOUT_S,
            )
            partial.replace(library)  # atomic: readers see all of it or nothing
        except (OSError, subprocess.SubprocessError) as error:
            partial.unlink(missing_ok=True)
            stderr = getattr(error, "stderr", None) or b""
            return _failed(f"{error} {stderr.decode(errors='replace')[-500:]}".strip())
        return CompiledNlp(library, "compiled", compile_s=time.perf_counter() - t0)


def _start_background_compile(cc: str, source: Path, library: Path) -> None:
    """Compile a copy of ``source`` to ``library`` in a daemon thread (once per library)."""
    with _background_lock:
        if library in _compiling:
            return
        _compiling.add(library)
    scratch = Path(tempfile.mkdtemp(prefix="lowobs-nlp-bg-"))
    copy = scratch / source.name
    shutil.copyfile(source, copy)  # the caller's scratch directory goes when it returns

    def run() -> None:
        try:
            outcome = _compile(cc, copy, library)
            log.info("%s: %s in the background", library.name, outcome.status)
        finally:
            shutil.rmtree(scratch, ignore_errors=True)
            with _background_lock:
                _compiling.discard(library)

    threading.Thread(target=run, name=f"compile-{library.stem}", daemon=True).start()


def _failed(reason: str) -> CompiledNlp:
    log.warning("NLP not compiled (%s): solving in CasADi's virtual machine", reason)
    return CompiledNlp(None, f"failed: {reason}")


#: The functions ``nlpsol`` reads back from a library: the problem and the derivatives IPOPT uses.
_DERIVATIVES = ("nlp_f", "nlp_g", "nlp_grad", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l")


def _generate(nlp: dict[str, Any], name: str, directory: Path) -> Path:
    """Write the C source of the NLP's functions into ``directory`` and return its path.

    This is what ``Function.generate_dependencies`` writes, done with a ``CodeGenerator`` so
    that the file can go to a directory of our choosing (``generate_dependencies`` writes to the
    working directory, which a multi-threaded service must not change).
    """
    symbolic = ca.nlpsol(name, "ipopt", nlp, {"expand": False})
    generator = ca.CodeGenerator(f"{name}.c")
    x, p = nlp["x"], nlp["p"]
    generator.add(ca.Function("nlp", [x, p], [nlp["f"], nlp["g"]], ["x", "p"], ["f", "g"]))
    for function in _DERIVATIVES:
        generator.add(symbolic.get_function(function))
    return Path(generator.generate(f"{directory}/"))


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    with path.open("a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)
