"""How a long run stops, and the lock that makes a run folder one process's: the stop signals, the callback
that stops ``learn()`` at the next step so that the run can save (and ``stopping_at_a_step``, which installs it for a
block: ``experts train``), and the run folder's lock (used by ``train``)."""

import contextlib
import pathlib
import signal
import sys
import threading
from typing import Any, Iterator, List, Optional

from stable_baselines3.common.callbacks import BaseCallback

from sb3_vgcrl.checks import UserError

try:
    import fcntl
except ImportError:  # Windows: no run-folder lock
    fcntl = None  # type: ignore[assignment]

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopOnSignal(BaseCallback):
    """Stops ``learn()`` at the next env step after SIGINT or SIGTERM, and keeps later signals from
    interrupting the save that follows (:attr:`signum`: the first one's number, else None).

    SB3 stops before it stores the transition of that step: the buffer holds ``num_timesteps - n_envs``
    transitions, and its unfinished episodes are cut when it is loaded (HER's ``truncate_last_traj``)."""

    def __init__(self) -> None:
        super().__init__()
        self.signum: Optional[int] = None

    def handle(self, signum: int, frame: Any) -> None:
        name = signal.Signals(signum).name
        if self.signum is None:
            self.signum = signum
            print(f"\n{name}: finishing this step, then saving; wait for it (another signal does not "
                  f"interrupt the save)", file=sys.stderr)
        else:
            print(f"{name}: still saving; wait", file=sys.stderr)

    def _on_step(self) -> bool:
        return self.signum is None


_held_locks: List[Any] = []


def lock_run_folder(run: pathlib.Path) -> None:
    """Hold ``<run>/.lock`` (flock) until this process exits: a second train in the same folder (two
    ``--resume``, an orphaned sweep trial) is refused instead of writing over the first."""
    if fcntl is None:
        return
    lock = open(run / ".lock", "a")
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        lock.close()
        raise UserError(f"--resume: {run} is in use by another train process; wait for it or stop it") from None
    _held_locks.append(lock)


def release_run_folder(run: pathlib.Path) -> None:
    """Let go of ``<run>/.lock`` at the run's end and remove it (the folder is complete; a later ``--resume``
    makes it again). Removed before it is unlocked, so that no process can take the lock of a file that is gone."""
    (run / ".lock").unlink(missing_ok=True)
    for lock in [held for held in _held_locks if pathlib.Path(held.name).parent == run]:
        _held_locks.remove(lock)
        lock.close()


@contextlib.contextmanager
def stop_signals_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back during the block (in the main thread; elsewhere they never arrive):
    one that comes meanwhile is delivered when the block ends."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield
        return
    held = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, held)


@contextlib.contextmanager
def stopping_at_a_step() -> Iterator[StopOnSignal]:
    """During the block SIGINT and SIGTERM stop ``learn()`` at the next env step (pass the yielded
    :class:`StopOnSignal` as a callback), so that the caller saves at that step instead of dying inside an update;
    the previous handlers are restored after. Outside the main thread signals are the caller's: nothing is installed.
    (``train`` installs its handlers in two phases itself: before ``learn()`` a signal stops at once.)"""
    stop = StopOnSignal()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    previous = {signum: signal.getsignal(signum) for signum in STOP_SIGNALS}
    for signum in STOP_SIGNALS:
        signal.signal(signum, stop.handle)
    try:
        yield stop
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
