"""
The one thread that does all of a recognizer's torch work: building, warm-up, windows.

ROS-free: the node hands it snapshots and functions, and it runs them in
order. Every torch op of the process runs on this thread (see
:class:`InferenceWorker` for the measured reason).
"""

import atexit
import queue
import threading
from typing import Any, Optional
import weakref

#: Seconds the inference thread may take to finish its window at shutdown (SIGINT/SIGTERM must
#: end the process within 2 s; a window is well under a second on the default model).
STOP_TIMEOUT_SEC = 1.0
#: Seconds the interpreter's exit waits, beyond that, for a window still in flight: exiting
#: under a running torch op aborts the process ("terminate called without an active
#: exception", SIGABRT; or SIGSEGV), so a slow last window (a loaded CPU) is waited for.
EXIT_TIMEOUT_SEC = 5.0

#: Workers whose thread may still run (weak: a stopped, dropped worker is gone).
_LIVE: 'weakref.WeakSet[Any]' = weakref.WeakSet()


@atexit.register
def _stop_live_workers() -> None:
    """Stop every worker still running and wait for its window before the interpreter exits."""
    for worker in list(_LIVE):
        worker.stop(EXIT_TIMEOUT_SEC)


class _Call:
    """A function for the inference thread to run, and what came of it."""

    def __init__(self, fn: Any) -> None:
        self.fn = fn
        self.done = threading.Event()
        self.value: Any = None
        self.error: Optional[BaseException] = None

    def __call__(self) -> None:
        try:
            self.value = self.fn()
        except BaseException as exc:  # noqa: B036 - handed back to the caller, who re-raises
            self.error = exc
        finally:
            self.done.set()


class InferenceWorker:
    """
    One thread that does all of the node's torch work: building, warm-up, windows.

    The timer asks :meth:`idle` before cutting a window, so a window is never
    cut only to be dropped; when inference is slower than the stride the
    ticks in between are counted as ``busy`` skips.

    The model is loaded and warmed up here too (:meth:`call`), not on the
    executor's thread: every thread that runs a torch op in parallel gets a
    team of OpenMP threads of its own, and once libgomp manages more threads
    than there are cores it stops spinning between parallel regions and
    sleeps instead. Measured on 2 cores: a bf16 window took 60 ms instead
    of 47 ms, with the second core idle 45 % of the time, as soon as the
    main thread had run one parallel op before the inference thread.
    """

    #: Snapshots waiting at most (a newer window is never queued behind an older one).
    capacity = 1

    def __init__(self, run: Any) -> None:
        self._run = run
        self._queue: 'queue.Queue[Any]' = queue.Queue(maxsize=self.capacity)
        self._pending = 0  # submitted and not finished (queued or running)
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._loop, name='skobj_inference', daemon=True)
        self._thread.start()
        _LIVE.add(self)

    def idle(self) -> bool:
        """Return whether nothing is running or queued."""
        with self._lock:
            return self._pending == 0

    def queued(self) -> Any:
        """Return how many items wait (not counting the one running)."""
        return self._queue.qsize()

    def submit(self, snap: Any) -> None:
        """Queue one snapshot for inference."""
        self._put(snap)

    def _put(self, item: Any) -> None:
        with self._lock:
            self._pending += 1
        self._queue.put(item)

    def call(self, fn: Any) -> Any:
        """Run ``fn()`` on the inference thread; return its value or raise its exception."""
        job = _Call(fn)
        self._put(job)
        job.done.wait()
        if job.error is not None:
            raise job.error
        return job.value

    def _loop(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            try:
                item() if isinstance(item, _Call) else self._run(item)
            finally:
                with self._lock:
                    self._pending -= 1

    def stop(self, timeout: float = STOP_TIMEOUT_SEC) -> bool:
        """
        Drop a queued window, let the one in progress finish (``timeout`` s), end the thread.

        Return whether the thread has ended; if not, it ends after its window,
        and the interpreter's exit waits for that (:data:`EXIT_TIMEOUT_SEC`).
        """
        while True:
            try:
                self._queue.put_nowait(None)
                break
            except queue.Full:
                try:
                    self._queue.get_nowait()
                except queue.Empty:
                    pass
        self._thread.join(timeout)
        if self._thread.is_alive():
            return False
        _LIVE.discard(self)
        return True
