"""Compiled kernels on a cold numba cache: run at once, compile in the background.

numba compiles the plant's kernel (``plant_sim.integrator._plant_step`` with ``_deriv``) in
about 13 s on the 2-core machine when its cache is empty (``__pycache__`` next to the sources,
or NUMBA_CACHE_DIR), the observers' (``autopilot.observers.predict``) and the bounded law's
(``autopilot.control.underactuated_kernel``) in 2-8 s each, about 35 s for a closed-loop run's
kernels: the first run after an install, or after an upgrade of numba. Instead of waiting,

- the caller runs the kernel's own Python code (the function numba compiles, run by the
  interpreter on the same float64 values, with the same operations in the same order: the same
  rows bit for bit, ``tests/test_plant_jit.py``; 7.6 ms for a tick's 4 steps on the 2-core
  machine, about 100x the compiled kernel, so a run goes at about 2.6x real time meanwhile);
- a child process (``python -m auv.jit``, given the call's numba signature) compiles
  the kernel into the cache; one child at a time per process, the plant's first (its
  interpreted step is the slowest), then the others in the order of their first calls;
- when it is done, the compiled kernel is loaded from the cache and used from the next call
  on. A warm cache is loaded at the first call, as before.

So a run is the same whenever the switch happens, and the first step comes after the imports,
not after the compile. ``wait()`` blocks until the compiled kernel is in use (the realtime
plant calls it before its clock starts: the interpreted step is too slow for a deadline). At
exit a process waits for its child, so the cache it started is written and no child outlives
it. One difference: the compiled kernel raises ZeroDivisionError on a float division by zero
(numba's Python error model) where the interpreted one gives inf or NaN; the plant divides
only by the quaternion norm and the thruster time constant, neither 0 in a run.

``AUV_JIT``: ``background`` (default), ``wait`` (compile in the process, before the first
step), ``python`` (never compile: the interpreted kernel only, for tests).
"""
from __future__ import annotations

import atexit
import os
import pickle
import subprocess
import sys
import tempfile
import time
import types
from typing import Any, Callable

import numpy as np

MODES = ("background", "wait", "python")
_WAIT_AT_EXIT_S = 300.0


def preload_blas_probe() -> bool:
    """Make numba's BLAS probe cheap; True if it was done here.

    numba sets up its CPU target at the first kernel load, cached or compiled, and there
    probes for BLAS with ``import scipy.linalg.cython_blas``: that runs scipy.linalg's package
    init, 0.27-0.38 s of CPU of every process start here (all of scipy.linalg, which no kernel
    of ours calls). Loaded here is just that extension module, under its own name, so the probe
    finds it and numba's BLAS support is what it was; a later ``import scipy.linalg`` runs the
    package init as usual and takes the same module (``tests/test_plant_jit.py``). Nothing is
    done when scipy.linalg is in already, or when the module is not where a scipy wheel has it."""
    name = "scipy.linalg.cython_blas"
    if "scipy.linalg" in sys.modules or name in sys.modules:
        return False
    import importlib.machinery
    import importlib.util
    from pathlib import Path
    spec = importlib.util.find_spec("scipy")
    if spec is None or not spec.submodule_search_locations:
        return False
    folder = Path(next(iter(spec.submodule_search_locations))) / "linalg"
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        if (folder / f"cython_blas{suffix}").is_file():
            break
    else:
        return False
    ext = importlib.util.spec_from_file_location(name, folder / f"cython_blas{suffix}")
    module = importlib.util.module_from_spec(ext)
    sys.modules[name] = module
    try:
        ext.loader.exec_module(module)
    except Exception:                     # e.g. a build whose module needs its package: the usual way
        del sys.modules[name]
        return False
    return True


preload_blas_probe()


_F64 = np.dtype(np.float64)


def as_kernel_array(a: Any) -> np.ndarray:
    """``a`` as the one array type the kernels are compiled for (float64, C-contiguous,
    writeable): ``a`` itself when it is one, else a float64 copy. numba compiles a new signature
    for a read-only or float32 array, in the calling thread: a stall of a second or more in the
    middle of a run (``tests/test_control_speed.py``). The stack's own arrays are all of this
    type; a plugin's may not be (a sample's arrays are read-only)."""
    if type(a) is np.ndarray and a.dtype is _F64 and a.flags.carray:    # carray: C-contiguous,
        return a                                                          # aligned, writeable
    return np.array(a, dtype=np.float64)



def mode() -> str:
    m = os.environ.get("AUV_JIT", "background")
    if m not in MODES:
        raise ValueError(f"AUV_JIT must be one of {', '.join(MODES)}, got {m!r}")
    return m


def interpreted(disp: Any, **callees: Any) -> Callable:
    """The Python function numba compiles in ``disp``, with the compiled functions it and they
    call (``callees``: name -> dispatcher, every level) replaced by their own Python functions,
    so that calling it compiles nothing."""
    def plain(d: Any, suffix: str = "") -> types.FunctionType:
        py = d.py_func
        return types.FunctionType(py.__code__, dict(py.__globals__), py.__name__ + suffix, py.__defaults__)
    funcs = {name: plain(c) for name, c in callees.items()}
    f = plain(disp, "_interpreted")
    for fn in (f, *funcs.values()):
        fn.__globals__.update(funcs)

    def call(*args):
        with np.errstate(all="ignore"):                  # as compiled code: no warnings
            return f(*args)
    return call


def _signature(disp: Any, args: tuple) -> tuple:
    return tuple(disp.typeof_pyval(a) for a in args)


def _load_cached(disp: Any, sig: tuple) -> bool:
    """Load the compiled kernel for ``sig`` from numba's cache into ``disp``, as
    ``Dispatcher.compile`` does before it compiles (numba 0.6x: its cache-hit branch); False
    when the cache does not have it (or cannot be read: then the caller compiles).

    Without numba's ``target_context.refresh()`` first: that imports and installs every
    lowering and typing registry numba has (0.15-0.3 s of CPU of every process start here,
    ``tests/test_plant_jit.py``), which a compile needs and the load of a compiled library does
    not (its C helpers are linked by the context's creation; the runtime it allocates with is
    started here). Where that load fails all the same, numba's own load, refresh and all."""
    if disp.overloads.get(sig) is not None:
        return True
    ctx = disp.targetctx
    try:
        from numba.core.runtime import rtsys
        rtsys.initialize(ctx)
        cres = disp._cache._load_overload(sig, ctx)
    except Exception:                                    # numba's own way, refresh first
        try:
            cres = disp._cache.load_overload(sig, ctx)
        except Exception:                                # an unreadable cache: compile
            return False
    if cres is None:
        return False
    try:
        disp._cache_hits[sig] += 1
        if not cres.objectmode:
            ctx.insert_user_function(cres.entry_point, cres.fndesc, [cres.library])
        disp.add_overload(cres)
        return True
    except Exception:
        return False


class _CompileQueue:
    """This process's kernels waiting for a background compile: one child at a time (each
    child imports numba and compiles alone; several at once on the 2-core machine would slow
    the run they compile for, and each other). A kernel joins at its first call and its child
    may start from its next call on, so the kernels first called in the same tick are all
    there to choose from: the lowest ``priority`` first (the plant's: its interpreted step is
    the slowest), then in first-call order."""

    def __init__(self) -> None:
        self.running: BackgroundKernel | None = None
        self.waiting: list[BackgroundKernel] = []

    def busy(self) -> bool:
        r = self.running
        return r is not None and r._child is not None and r._child.poll() is None

    def pump(self) -> None:
        """Start the next waiting kernel's child if none is compiling."""
        while self.waiting and not self.busy():
            k = min(self.waiting, key=lambda w: w.priority)
            self.waiting.remove(k)
            if k._start(k._sig):
                self.running = k
            else:
                k._no_child = True                        # it compiles in the process instead


_QUEUE = _CompileQueue()


class BackgroundKernel:
    """A compiled function (numba dispatcher ``disp`` with ``cache=True``) called as
    ``kernel(*args)``: compiled when its cache is warm, else interpreted while a child process
    compiles it (see the module doc; one child at a time per process, ``priority`` 0 before 1,
    then in the order the kernels were first called). One per kernel and process: the
    dispatcher and its cache are the process's anyway."""

    def __init__(self, disp: Any, module: str, priority: int = 1, **callees: Any) -> None:
        self.disp = disp
        self.priority = priority
        self.module = module                              # imported by the child
        self.callees = callees
        self.fast: Callable | None = None                 # the compiled kernel, once in use
        self._py: Callable | None = None
        self._sig: tuple | None = None
        self._child: subprocess.Popen | None = None
        self._no_child = False
        self._log: Any = None
        self.switched_at: float | None = None   # s from the first call until the compiled one is in use
        self._t0 = 0.0

    def __call__(self, *args):
        f = self.fast
        if f is not None:
            return f(*args)
        return self._slow(args)

    def _slow(self, args: tuple):
        if self._py is None:                              # the first call
            self._t0 = time.perf_counter()
            m = mode()
            if not hasattr(self.disp, "py_func"):         # NUMBA_DISABLE_JIT: a plain function
                self.fast = self.disp
                return self.disp(*args)
            self._py = interpreted(self.disp, **self.callees)
            if m == "python":
                return self._py(*args)
            sig = _signature(self.disp, args)
            if m == "wait" or _load_cached(self.disp, sig):
                return self._use_compiled(args)
            self._sig = sig
            _QUEUE.waiting.append(self)                   # its child may start from the next call
        elif self._child is not None:
            if self._child.poll() is not None:
                return self._use_compiled(args)
        elif mode() != "python":
            _QUEUE.pump()                                 # started when the one before is done
        if self._no_child:
            return self._use_compiled(args)
        return self._py(*args)

    def _start(self, sig: tuple) -> bool:
        """The child that compiles ``sig`` into the cache; False if it could not start."""
        try:
            self._log = tempfile.TemporaryFile()
            # the child imports the code this process runs (its sys.path), so that it
            # compiles the same source file into the cache this process reads
            env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
            self._child = subprocess.Popen(
                [sys.executable, "-m", "auv.jit", self.module, self.disp.py_func.__name__],
                stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=self._log, env=env)
            self._child.stdin.write(pickle.dumps(sig))
            self._child.stdin.close()
        except OSError:
            self._child = None
            return False
        atexit.register(self._reap)
        return True

    def _use_compiled(self, args: tuple):
        """From now on the compiled kernel: loaded from the cache the child wrote (compiled
        here if the child failed, or if there was none)."""
        self.fast = self.disp
        if self._child is not None and self._child.returncode not in (None, 0):
            self._log.seek(0)
            tail = self._log.read().decode(errors="replace").strip().splitlines()[-1:]
            print(f"{self.disp.py_func.__name__}: the background compile failed ({' '.join(tail)}); "
                  "compiling here", file=sys.stderr)
        y = self.disp(*args)
        self.switched_at = time.perf_counter() - self._t0      # loaded (or compiled) and run
        return y

    def wait(self) -> None:
        """Block until the compiled kernel is the one in use (after at least one call): its
        child's compile, or, while it waits for another kernel's, the compile in this process
        at the next call."""
        if self.fast is None and self._child is not None:
            self._child.wait()
            self.fast = self.disp
            self.switched_at = time.perf_counter() - self._t0
        if self.fast is None and self._py is not None and mode() != "python":
            if self in _QUEUE.waiting:
                _QUEUE.waiting.remove(self)
            self.fast = self.disp

    def _reap(self) -> None:
        """At exit: let the child finish the cache (bounded), so that none outlives us."""
        c = self._child
        if c is None or c.poll() is not None:
            return
        try:
            c.wait(timeout=_WAIT_AT_EXIT_S)
        except subprocess.TimeoutExpired:
            c.kill()
            c.wait()


def _compile_main(argv: list[str]) -> int:
    """``python -m auv.jit MODULE FUNCTION``: compile MODULE.FUNCTION for the pickled
    numba signature on stdin into numba's cache."""
    import importlib
    module, name = argv
    disp = getattr(importlib.import_module(module), name)
    sig = pickle.loads(sys.stdin.buffer.read())
    disp.compile(sig)
    return 0


if __name__ == "__main__":
    sys.exit(_compile_main(sys.argv[1:]))
