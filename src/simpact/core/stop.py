"""Stopping a run from outside: SIGTERM or SIGHUP (a scheduler, a container, a bench supervisor) and Ctrl-C.

A command runs inside :func:`stoppable`. A signal there raises in the main thread (``Terminated`` for SIGTERM and
SIGHUP, ``KeyboardInterrupt`` for SIGINT) and sets one event that every wait polls (:func:`sleep`), so a thread
waiting for a hand-written reply or a backoff stops at once instead of holding the process open. On the way out
the cleanups registered with :func:`on_stop` run: they kill the rollout workers, the bridge servers and the Ray
tasks a run started, so that no process of it is left behind. Run directories are written as a run goes, so what
finished is kept and the run resumes.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator

log = logging.getLogger("simpact")

_EVENT = threading.Event()
_CLEANUPS: list[Callable[[], None]] = []
_LOCK = threading.Lock()


class Terminated(BaseException):
    """The process was asked to stop (SIGTERM, SIGHUP). A BaseException, like KeyboardInterrupt, so that no
    ``except Exception`` on the way takes it for a failed step and goes on."""

    def __init__(self, signum: int):
        super().__init__(f"stopped by {signal.Signals(signum).name}")
        self.signum = signum


class Stopped(BaseException):
    """Raised in a waiting thread once a stop was requested (the main thread carries the signal itself)."""


def requested() -> bool:
    """Whether this process has been asked to stop."""
    return _EVENT.is_set()


def request() -> None:
    """Ask every wait to stop (the signal handlers do this)."""
    _EVENT.set()


def reset() -> None:
    """Forget a stop request (tests that stop a run and go on in the same process)."""
    _EVENT.clear()


def sleep(seconds: float) -> None:
    """``time.sleep`` that ends at once with ``Stopped`` when a stop is requested."""
    if _EVENT.wait(max(0.0, seconds)):
        raise Stopped("the run was asked to stop")


def on_stop(fn: Callable[[], None]) -> Callable[[], None]:
    """Register ``fn`` to run when a stoppable block ends by a signal (kill what the run started)."""
    with _LOCK:
        if fn not in _CLEANUPS:
            _CLEANUPS.append(fn)
    return fn


def run_cleanups() -> None:
    """Run every registered cleanup; one that fails is logged and the others still run."""
    with _LOCK:
        fns = list(_CLEANUPS)
    for fn in fns:
        try:
            fn()
        except Exception as exc:  # noqa: BLE001 - stopping must go on whatever one cleanup does
            log.warning("cleanup %s failed while stopping: %s", getattr(fn, "__name__", fn), exc)


def exit_within(seconds: float, code: int) -> None:
    """End the process with ``code`` after ``seconds`` if its normal exit has not finished by then.

    The normal exit joins the process pools' manager threads; one that waits on a worker the forkserver was
    still starting when the cleanups ran (it was not there to kill) would hold a stopped run open for as long
    as that worker's rollout takes. The cleanups run once more, then ``os._exit``."""

    def backstop() -> None:
        time.sleep(seconds)  # a daemon thread: a normal exit within the time ends it unseen
        log.warning("exit did not finish within %.0f s of the stop; ending the process", seconds)
        run_cleanups()
        with contextlib.suppress(Exception):
            sys.stdout.flush()
            sys.stderr.flush()
        os._exit(code)

    threading.Thread(target=backstop, name="simpact-exit-backstop", daemon=True).start()


def _raise_terminated(signum: int, _frame: object) -> None:
    _EVENT.set()
    raise Terminated(signum)


def _raise_interrupt(_signum: int, _frame: object) -> None:
    _EVENT.set()
    raise KeyboardInterrupt


@contextlib.contextmanager
def stoppable() -> Iterator[None]:
    """Run the block so that SIGTERM, SIGHUP and SIGINT stop it cleanly (see the module docstring); the signal's
    exception propagates after the cleanups. Outside the main thread this only runs the block."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGHUP, signal.SIGINT)}
    signal.signal(signal.SIGTERM, _raise_terminated)
    signal.signal(signal.SIGHUP, _raise_terminated)
    signal.signal(signal.SIGINT, _raise_interrupt)
    try:
        yield
    except (Terminated, KeyboardInterrupt):
        _EVENT.set()
        for s in old:  # a second signal while cleaning up must not interrupt the cleanups
            signal.signal(s, signal.SIG_IGN)
        run_cleanups()
        raise
    finally:
        for s, h in old.items():
            signal.signal(s, h)
