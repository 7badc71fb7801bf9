"""Which numerical kernel runs the hot loops: numba-compiled, or the plain-Python reference.

The compiled kernels (the lumped model's backward sweep, the simulator's
residual and Jacobian) are written once as plain loops. :func:`jit` wraps
such a function so that it is compiled by numba (``cache=True``: compiled
once per machine and kept on disk next to the source) the first time it is
*called*, never at import: ``import needlebend`` and the CLI's start do not
load numba. Where numba is missing or fails, or with the environment
variable ``NEEDLEBEND_KERNEL=python``, the same function runs as Python.

:func:`kernel_name` says which is in use (``needlebend --version`` prints it)
without importing numba.
"""

from __future__ import annotations

import contextlib
import functools
import importlib.util
import os
import warnings

__all__ = ["jit", "kernel_name", "compiled_available", "active", "load", "preload", "Switch", "WORK_THRESHOLD"]

_ENV = "NEEDLEBEND_KERNEL"
#: Joint steps of Python sweeps (~1 s of work) after which loading numba (~0.3–0.6 s) pays for itself.
WORK_THRESHOLD = 3e6
_state: dict = {"numba": None, "active": False, "work": 0.0, "forced": None}  # numba: None not tried, False unavailable, or the module


def _wanted() -> str:
    choice = os.environ.get(_ENV, "auto").strip().lower() or "auto"
    if choice not in ("auto", "numba", "python"):
        raise ValueError(f"{_ENV} must be 'auto', 'numba' or 'python' (got {choice!r})")
    return choice


def _numba():
    """The numba module, imported on first need; False when it is unavailable or disabled."""
    if _state["numba"] is None:
        if _wanted() == "python":
            _state["numba"] = False
        else:
            try:
                import numba
            except Exception:  # not installed, or a broken install: the Python reference runs
                _state["numba"] = False
            else:
                _state["numba"] = numba
    return _state["numba"]


def compiled_available() -> bool:
    """True when the compiled kernels will be used (numba importable and not disabled); loads nothing."""
    if _state["numba"] is not None:
        return _state["numba"] is not False
    return _wanted() != "python" and importlib.util.find_spec("numba") is not None


def preload() -> bool:
    """Import numba now without switching the tally's kernels on (a process about to fork workers that will use it).

    True when numba is available and not disabled.
    """
    return bool(_numba())


def load() -> bool:
    """Use the compiled kernels from now on (imports numba); False when they are unavailable or disabled."""
    if not _state["active"] and _numba():
        _state["active"] = True
    return _state["active"]


def active(work: float = 0.0) -> bool:
    """Whether the lumped model's compiled kernels run now.

    True once loaded (:func:`load`, or ``NEEDLEBEND_KERNEL=numba``); otherwise
    ``work`` (joint steps the caller is about to do) is added to a tally and
    the compiled kernels are loaded when it passes :data:`WORK_THRESHOLD`: a
    single prediction never pays numba's import, a long identification or a
    service does after its first second (a ski-rental rule).
    """
    if _state["active"]:
        return True
    if _state["numba"] is False:
        return False
    _state["work"] += work
    if _state["work"] >= WORK_THRESHOLD:
        return load()
    if _state["forced"] is None:
        _state["forced"] = _wanted() == "numba"
    return load() if _state["forced"] else False


class Switch:
    """One module's choice between its compiled loops and the numpy expressions they stand for.

    ``switch(seconds)`` is True when the compiled loops are to run for work
    that would take numpy ``seconds`` (told to :func:`active`'s tally), unless
    :meth:`forced` decides. Forced on where numba is unavailable, the loops
    run as plain Python if ``python_loops``, else numpy runs.
    """

    def __init__(self, *, python_loops: bool = False):
        self._python_loops = python_loops
        self._forced: bool | None = None

    def __call__(self, seconds: float) -> bool:
        if self._forced is not None:
            return self._forced and (self._python_loops or compiled_available())
        return active(seconds * WORK_THRESHOLD)

    @contextlib.contextmanager
    def forced(self, flag: bool):
        """Within the block the compiled loops run (``True``) or numpy (``False``): for tests and benchmarks
        that compare the two, which give the same numbers. The lumped model's kernel choice is left alone."""
        saved, self._forced = self._forced, bool(flag)
        try:
            yield
        finally:
            self._forced = saved


def kernel_name() -> str:
    """``"numba <version>"`` when the compiled kernels are in use, else ``"python"``; imports nothing heavy."""
    if not compiled_available():
        return "python"
    numba = _state["numba"]
    if numba:
        return f"numba {numba.__version__}"
    from importlib.metadata import PackageNotFoundError, version

    try:
        return f"numba {version('numba')}"
    except PackageNotFoundError:
        return "numba"


_registry: dict[str, list] = {}  # module name -> its @jit functions, compiled together


def _compile_module(module: str):
    """Compile every @jit function of ``module`` and bind the compiled ones in its namespace.

    Binding them there is what lets compiled functions call each other (numba
    resolves a callee from the caller's globals). Returns False without numba.
    """
    numba = _numba()
    if not numba:
        return False
    fns = _registry[module]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", category=numba.NumbaWarning)  # e.g. an unwritable cache
            compiled = {fn.__name__: numba.njit(cache=True, nogil=True)(fn) for fn in fns}
    except Exception:  # pragma: no cover - a numba that cannot compile here: Python for good
        _state["numba"] = False
        return False
    for fn in fns:
        fn.__globals__[fn.__name__] = compiled[fn.__name__]
    return compiled


def jit(fn):
    """``fn`` compiled by numba (nopython, cached on disk) on the first call of a function of its module.

    Without numba (or if compiling fails) ``fn`` runs as Python. The wrapper
    keeps ``fn`` as ``.py_func``.
    """
    _registry.setdefault(fn.__module__, []).append(fn)
    target = None

    @functools.wraps(fn)
    def call(*args):
        nonlocal target
        if target is None:
            compiled = _compile_module(fn.__module__)
            target = compiled[fn.__name__] if compiled else fn
            if compiled:
                try:
                    return target(*args)
                except numba_errors():  # typing failed for these arguments: Python for good
                    _state["numba"] = False
                    target = fn
        return target(*args)

    call.py_func = fn
    return call


def entry_point(fn, *example):
    """The compiled entry of the @jit function ``fn`` for the argument types of ``example`` (called once with it).

    Calling the entry directly skips numba's per-call type dispatch (~0.4 µs),
    which matters for µs-long kernels; the caller must then always pass the
    same types. Without numba, ``fn`` itself.
    """
    fn(*example)
    source = getattr(fn, "py_func", fn)
    compiled = source.__globals__.get(source.__name__)
    overloads = getattr(compiled, "overloads", None)
    if not overloads or len(compiled.signatures) != 1:
        return fn
    return overloads[compiled.signatures[0]].entry_point


def numba_errors():
    """The exception classes numba raises when it cannot compile (lazy: numba is imported only when used)."""
    numba = _state["numba"]
    return (numba.core.errors.NumbaError,) if numba else ()
