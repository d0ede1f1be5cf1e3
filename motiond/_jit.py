"""Compile plain-Python scalar kernels with numba, where numba is available.

Kernels in this project are written in scalar loops that are valid Python as they stand
(the tests run them that way against the numpy references) and compile unchanged. One
module's helpers are jitted in its own namespace first, so the main kernel calls jitted
callees.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any


def compile_kernel(
    namespace: dict[str, Any], helpers: Iterable[str], main: str
) -> Callable[..., Any] | None:
    """Jit ``helpers`` in ``namespace`` (replacing them there), then ``main``; None without numba.

    Compiled code is cached on disk (``cache=True``), so only the first process compiles.
    """
    try:
        import numba
    except ImportError:  # pragma: no cover - numba is a declared dependency
        return None
    # the GIL is kept: the kernels run in the control loop's thread, and a released GIL lets a
    # Zenoh callback in, which the loop then waits for (measured: benchmarks/loop.py)
    jit = numba.njit(cache=True, nogil=False)
    for (
        name
    ) in helpers:  # a helper imported from a module that compiled it already: re-jit its source
        namespace[name] = jit(getattr(namespace[name], "py_func", namespace[name]))
    main_function = namespace[main]  # a helper of another kernel may have been jitted already
    kernel: Callable[..., Any] = jit(getattr(main_function, "py_func", main_function))
    return kernel


class KernelLoader:
    """``load_kernel()`` of a kernel module: compiles on the first call, then returns the same.

    Without numba it returns the plain-Python ``main`` (``plain_fallback``), or None for a
    caller that has a faster numpy path of its own.
    """

    def __init__(
        self,
        namespace: dict[str, Any],
        helpers: Iterable[str],
        main: str,
        plain_fallback: bool = True,
    ) -> None:
        self._namespace = namespace
        self._helpers = tuple(helpers)
        self._main = main
        self._plain_fallback = plain_fallback
        self._kernel: Callable[..., Any] | None = None
        self._tried = False

    def __call__(self) -> Any:
        if not self._tried:
            self._tried = True
            self._kernel = compile_kernel(self._namespace, self._helpers, self._main)
        if self._kernel is None and self._plain_fallback:
            return self._namespace[self._main]
        return self._kernel
