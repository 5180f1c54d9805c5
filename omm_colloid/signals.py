"""Stop signals (SIGINT, SIGTERM) for the commands, the job pools and the drying loop.

Light on purpose (no OpenMM): :func:`omm_colloid.cli.quiet_pipe`, through which every command
and run script ends, uses :class:`interrupt_once` so that SIGTERM stops a command with one
line and 128 + 15 as Ctrl-C does, instead of killing it without a word.
"""
from __future__ import annotations

import time

__all__ = ["REPEAT_GRACE_S", "StopRequest", "InterruptOnce", "interrupt_once",
           "install_signal_handlers", "restore_signal_handlers", "default_handlers",
           "interrupt_signal", "WorkerLost", "in_job", "leave_signal", "deferred_signals"]


class WorkerLost(RuntimeError):
    """A job pool's worker process died (SIGKILL, the kernel's out-of-memory killer): the
    pool stops (:func:`omm_colloid.paper.pool_map`) and the command ends with this one line
    and exit 1 (:func:`omm_colloid.cli.quiet_pipe`)."""


def install_signal_handlers(signals, handler):
    """Set ``handler`` for each of ``signals`` and return the old handlers, {signal: old},
    for :func:`restore_signal_handlers`. Only the main thread may set handlers; in any other
    thread (a Dask worker's) nothing is set and {} returned."""
    import signal
    import threading
    if threading.current_thread() is not threading.main_thread():
        return {}
    return {sig: signal.signal(sig, handler) for sig in signals}


def restore_signal_handlers(old):
    import signal
    for sig, handler in old.items():
        signal.signal(sig, handler)


#: seconds after a stop signal in which the same signal again is the same request
REPEAT_GRACE_S = 1.0


class StopRequest:
    """The repeat-grace rule of stop signals, in one place: the first signal noted is the
    request (``signum``, None before); the same signal again within :data:`REPEAT_GRACE_S`
    of it is the same request, sent twice (``timeout`` and ``kill -- -PGID`` signal a
    process and its group); later, it is pressed again (Ctrl-C twice: stop at once).
    ``StopRequest(signum)`` notes ``signum`` at once. :class:`InterruptOnce`,
    :class:`deferred_signals` (and the drying loop's ``protocol._Interrupt``, one) use it."""

    def __init__(self, signum=None):
        self.signum, self._at = None, None
        if signum is not None:
            self.note(signum)

    def note(self, signum):
        """Note ``signum``: True when it is this request's signal pressed again (more than
        :data:`REPEAT_GRACE_S` after the request), else False (the request itself, the same
        again within the grace, or a signal of the other kind)."""
        now = time.monotonic()
        if self.signum is None:
            self.signum, self._at = signum, now
            return False
        return signum == self.signum and now - self._at > REPEAT_GRACE_S


class InterruptOnce:
    """A signal handler that raises KeyboardInterrupt(signal number) in the main thread, once
    per request: the same signal again within :data:`REPEAT_GRACE_S` of the first (``timeout``
    and ``kill -- -PGID`` signal a process and its group) is dropped, a later one raises
    again (Ctrl-C pressed twice: stop at once). For the parents of job pools and sweeps."""

    def __init__(self):
        self._requests = {}   # signal: its last request (:class:`StopRequest`)

    def __call__(self, signum, frame):
        request = self._requests.get(signum)
        if request is not None and not request.note(signum):
            return
        self._requests[signum] = StopRequest(signum)
        raise KeyboardInterrupt(signum)


class interrupt_once:
    """Context manager: SIGINT and SIGTERM raise KeyboardInterrupt(signal number) through
    :class:`InterruptOnce` (the main thread only), the old handlers restored on exit. The
    parents of job pools (``paper.run_jobs``) and sweeps use it, so that SIGTERM stops their
    workers as Ctrl-C does instead of killing the parent alone."""

    def __enter__(self):
        import signal
        self._old = install_signal_handlers((signal.SIGINT, signal.SIGTERM), InterruptOnce())
        return self

    def __exit__(self, *exc):
        restore_signal_handlers(self._old)
        return False


class deferred_signals:
    """Context manager: SIGINT and SIGTERM are noted inside the block, not acted on; the
    first one noted is ``.signum`` (else None), for the caller to act on after it. The same
    signal again more than :data:`REPEAT_GRACE_S` later (Ctrl-C pressed twice) raises
    KeyboardInterrupt at once. For steps
    that must not be cut short and take seconds, such as a sweep's LocalCluster starting or
    closing: interrupted there, Dask left the half-started cluster to its exit hook (a
    traceback, and at times a hang). The main thread only, as :func:`install_signal_handlers`."""

    #: put the signal's old handler back before raising on a repeat (the drying loop's)
    restore_on_repeat = False

    def __enter__(self):
        import signal
        self._request = StopRequest()
        self._old = install_signal_handlers((signal.SIGINT, signal.SIGTERM), self._note)
        return self

    def _note(self, signum, frame):
        self.seen(signum)
        if self._request.note(signum):   # pressed again: stop at once (the review)
            if self.restore_on_repeat:
                import signal
                signal.signal(signum, self._old.get(signum, signal.SIG_DFL))
            raise KeyboardInterrupt(signum)

    def seen(self, signum):
        """Called with every signal noted (nothing here; the drying loop records it)."""

    @property
    def signum(self):
        return self._request.signum

    def __exit__(self, *exc):
        restore_signal_handlers(self._old)
        return False


def _exit_on_signal(signum, frame):
    raise SystemExit(128 + signum)


#: True while this process runs a pool's job (:func:`in_job`): :func:`leave_signal` then waits
_IN_JOB = False


def in_job(func, *args):
    """``func(*args)``, marked as a job of this pool worker: the pools submit their jobs
    through it, so that :func:`leave_signal` reaches a worker only between jobs."""
    global _IN_JOB
    _IN_JOB = True
    try:
        return func(*args)
    finally:
        _IN_JOB = False


def leave_signal():
    """The signal that asks a pool's worker to leave if it waits for work (in the job
    queue's get) and is ignored elsewhere: inside a job, or sending its result (SIGUSR1;
    None where there is none). ``paper.stop_workers`` sends it
    again and again after the stop: a worker whose drying ended after its step goes back to
    the job queue, whose read lock a worker killed outright while waiting there (SIGKILL) may
    hold forever; the signal ends that wait (the pool then ended within seconds, not after
    the 30 s grace)."""
    import signal
    return getattr(signal, "SIGUSR1", None)


def _leave_if_idle(signum, frame):
    # only where the worker waits for its next job, in the job queue's get(): after a job
    # it still sends the result, and a SystemExit amid that send had left a partial message
    # that the pool's reader then waited on for ever (the review: a 400 MB result)
    if not _IN_JOB and _waiting_for_work(frame):
        raise SystemExit(128 + signum)


def _waiting_for_work(frame):
    """Whether ``frame`` (the one a signal interrupted) runs inside a multiprocessing
    queue's ``get``: a pool worker waiting for its next job."""
    import os
    while frame is not None:
        code = frame.f_code
        if code.co_name == "get" and code.co_filename.endswith(os.path.join(
                "multiprocessing", "queues.py")):
            return True
        frame = frame.f_back
    return False


def default_handlers():
    """SIGINT and SIGTERM raise SystemExit(128 + signal): the initializer of pool workers,
    which a fork would hand the parent's :class:`InterruptOnce`. A drying sets its own
    handlers while it runs (it ends after its step); these act in a worker between jobs.
    Not SIG_DFL: an idle worker waits in the call queue's get() holding the queue's shared
    read lock; killed there outright it never releases it, and a worker that ends its drying
    after the stop then blocks on that lock until stop_workers kills it (STOP_GRACE_S).
    Not KeyboardInterrupt: raised there, out of the pool's worker loop, it prints a
    traceback (Ctrl-C to a pool with an idle worker). SystemExit unwinds the get(), releases
    the lock, and ends the worker without a word, its exit code 128 + signal
    (``paper.pool_map`` reads it). The :func:`leave_signal` ends it too, between jobs."""
    import signal
    signal.signal(signal.SIGINT, _exit_on_signal)
    signal.signal(signal.SIGTERM, _exit_on_signal)
    if leave_signal() is not None:
        signal.signal(leave_signal(), _leave_if_idle)


def interrupt_signal(exc):
    """The signal number a KeyboardInterrupt carries (:class:`InterruptOnce`), else SIGINT."""
    import signal
    return exc.args[0] if exc.args and isinstance(exc.args[0], int) else signal.SIGINT
