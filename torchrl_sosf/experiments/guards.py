"""What guards a run: its folder, its memory, its signals and its log.

* :func:`holds_run`: whether a folder holds a run's files (``checkpoint.pt`` or
  ``metrics.csv``); the run set-up (:func:`~torchrl_sosf.experiments.run_setup.output_folder`)
  refuses such a folder for a new run. :func:`remove_if_never_started` removes the
  folder of a run that stopped before its first batch.
* :func:`check_memory`: the replay buffer and a sampled batch must fit the memory.
* :func:`estimate_disk`: about how much disk the run folder will take (the line a run
  prints before its first frame).
* :class:`StopSignals`: ``SIGINT`` / ``SIGTERM`` stop the run after the current batch,
  with a final checkpoint (:class:`RunInterrupted`); a second signal stops at once.
* :class:`RunLog`: ``train.log`` in the run folder gets the run's messages and TorchRL's
  log lines; while the progress bar is shown, TorchRL's lines are printed above it
  (without colour codes) instead of through it.
"""

from __future__ import annotations

import logging
import os
import shutil
import signal
import threading
from pathlib import Path
from typing import Any, NamedTuple

from tqdm.auto import tqdm

from torchrl_sosf.experiments.config import ConfigError, TrainConfig

__all__ = [
    "RUN_FILES",
    "holds_run",
    "check_memory",
    "DiskEstimate",
    "estimate_disk",
    "RunInterrupted",
    "StopSignals",
    "RunLog",
    "say",
    "display_path",
    "is_new_folder",
    "remove_if_never_started",
]

#: the files that make a folder a run's (Hydra's ``.hydra/`` or an empty ``train.log`` do not)
RUN_FILES: tuple[str, ...] = ("checkpoint.pt", "metrics.csv")
_LOG = logging.getLogger("torchrl_sosf.run")
_LOG.propagate = False  # the console gets the message from tqdm.write, the file from here
_LOG.setLevel(logging.INFO)


def display_path(path: str | Path) -> str:
    """``path`` relative to the working directory when it lies under it (as typed).

    Examples:
        >>> display_path(Path.cwd() / "runs" / "a")
        'runs/a'
        >>> display_path("/elsewhere/b")
        '/elsewhere/b'
    """
    path = Path(path)
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def holds_run(folder: str | Path) -> bool:
    """Whether ``folder`` holds a run's files (``checkpoint.pt`` or ``metrics.csv``).

    Examples:
        >>> import tempfile
        >>> d = Path(tempfile.mkdtemp())
        >>> holds_run(d), holds_run(d / "missing")
        (False, False)
        >>> _ = (d / "metrics.csv").write_text("frames\\n")
        >>> holds_run(d)
        True
    """
    folder = Path(folder)
    return any((folder / name).is_file() for name in RUN_FILES)


def is_new_folder(folder: Path) -> bool:
    """Whether ``folder`` is missing or empty (a run may remove it if it never starts).

    Examples:
        >>> import tempfile
        >>> d = Path(tempfile.mkdtemp())
        >>> is_new_folder(d), is_new_folder(d / "missing"), is_new_folder(d.parent)
        (True, True, False)
    """
    return not folder.exists() or (folder.is_dir() and not any(folder.iterdir()))


def remove_if_never_started(folder: Path, was_new: bool) -> None:
    """Removes ``folder`` if this run created it and no batch was logged or checkpointed.

    Examples:
        >>> import tempfile
        >>> d = Path(tempfile.mkdtemp()) / "run"
        >>> d.mkdir()
        >>> _ = (d / "config.yaml").write_text("seed: 0\\n")
        >>> remove_if_never_started(d, was_new=True)
        >>> d.exists()
        False
    """
    if not was_new or not folder.is_dir() or (folder / "checkpoint.pt").exists():
        return
    metrics = folder / "metrics.csv"
    if metrics.is_file() and len(metrics.read_text().splitlines()) > 1:
        return  # it ran: its rows stay
    shutil.rmtree(folder, ignore_errors=True)


# -- memory ----------------------------------------------------------------------------
def _available_memory(device: Any) -> int | None:
    import torch

    if str(device).startswith("cuda") and torch.cuda.is_available():
        return int(torch.cuda.mem_get_info(torch.device(device))[0])
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def check_memory(cfg: TrainConfig, env: Any, available: int | None = None, device="cpu") -> int:
    """Refuses a replay buffer (plus a sampled batch) larger than the free memory.

    A transition is measured on ``env.fake_tensordict()`` (what the buffer stores per
    frame; with ``buffer.frame_once``, what a ``FrameOnceReplayBuffer`` keeps of it); the
    buffer holds ``buffer.size`` of them, a sampled batch ``optim.batch_size`` (counted 8
    times: the sample, its float copy and the activations). ``available``: bytes free
    (default: ``MemAvailable``, or the GPU's free memory for a CUDA device). Returns the
    bytes per stored transition.

    Raises:
        ConfigError: naming ``buffer.size`` / ``optim.batch_size`` and the estimate.

    Examples:
        >>> from torchrl_sosf.experiments.builders import make_env
        >>> cfg = TrainConfig()
        >>> env = make_env(cfg.env, num_envs=1, seed=0)
        >>> check_memory(cfg, env, available=2**40) < 2_000  # bytes per Axes transition
        True
        >>> cfg.buffer.size = 10**10
        >>> check_memory(cfg, env, available=2**34)  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: buffer.size=10000000000 needs about ...
    """
    fake = env.fake_tensordict()
    per = sum(v.numel() * v.element_size() for v in fake.values(True, True)) // max(fake.numel(), 1)
    per += 32  # the collector's trajectory ids and the like
    if cfg.loss.n_steps > 1:  # NStepReturns stores s_{t+k} beside s'
        nxt = fake.get("next")
        per += sum(
            v.numel() * v.element_size() for k, v in nxt.items(True, True) if "reward" not in k
        ) // max(fake.numel(), 1)
    batch_bytes = 8 * cfg.optim.batch_size * per
    if cfg.buffer.frame_once:  # FrameOnceReplayBuffer: ~1 frame and 8 ids, not 2 stacks
        from torchrl_sosf.data.frame_once import bytes_per_transition

        n_step = (("n_step", "pixels"),) if cfg.loss.n_steps > 1 else ()
        per = 32 + bytes_per_transition(fake, shifted_keys=n_step)
    buffer_bytes = cfg.buffer.size * per
    if available is None:
        available = _available_memory(device)
    if available is not None and buffer_bytes + batch_bytes > available:
        raise ConfigError(
            f"buffer.size={cfg.buffer.size} needs about {buffer_bytes / 2**30:,.1f} GB for the "
            f"replay buffer ({per:,} bytes per transition) and optim.batch_size="
            f"{cfg.optim.batch_size} about {batch_bytes / 2**30:,.1f} GB per batch, but "
            f"{available / 2**30:,.1f} GB of memory are free; lower buffer.size or "
            "optim.batch_size"
        )
    return int(per)


# -- disk ------------------------------------------------------------------------------
_LOG_BYTES_PER_BATCH = 1_024  # a metrics.csv row and the TorchRL CSV logger's lines, about
_FIXED_BYTES = 16_384  # config.yaml, summary.json, train.log, the buffer's metadata files


def _size(nbytes: int) -> str:
    """``"1.2 GB"``, ``"34.5 MB"`` or ``"16 kB"``."""
    for unit, scale in (("GB", 1e9), ("MB", 1e6)):
        if nbytes >= scale:
            return f"{nbytes / scale:,.1f} {unit}"
    return f"{max(nbytes / 1e3, 1):.0f} kB"


class DiskEstimate(NamedTuple):
    """About how many bytes a run folder will take, by part (:func:`estimate_disk`).

    ``buffer``: the replay buffer's dump in the last checkpoint (0 with
    ``checkpoint_buffer=false``); ``checkpoint``: ``checkpoint.pt``; ``logs``:
    ``metrics.csv``, the logger's files and the small files. ``peak``: while a checkpoint
    replaces the previous one both buffer dumps are on disk.

    Examples:
        >>> est = DiskEstimate(buffer=300_000_000, checkpoint=6_000_000, logs=2_000_000,
        ...                    transitions=15_000, per_transition=20_000, checkpoint_buffer=True)
        >>> est.total, est.peak
        (308000000, 614000000)
        >>> print(est.describe())  # doctest: +NORMALIZE_WHITESPACE
        [torchrl-sosf] disk: the run folder will take about 308.0 MB (replay buffer 300.0 MB:
        15,000 transitions of 20,000 bytes; checkpoint.pt 6.0 MB; logs 2.0 MB; up to 614.0 MB
        while a checkpoint is written); checkpoint_buffer=false keeps the buffer out
    """

    buffer: int
    checkpoint: int
    logs: int
    transitions: int
    per_transition: int
    checkpoint_buffer: bool

    @property
    def total(self) -> int:
        """The folder once the run has finished (its last checkpoint and logs)."""
        return self.buffer + self.checkpoint + self.logs

    @property
    def peak(self) -> int:
        """The most it holds: two buffer dumps and two state files while one replaces the other."""
        return self.total + self.buffer + self.checkpoint

    def describe(self) -> str:
        """The one line a run prints before its first frame."""
        if self.checkpoint_buffer:
            buffer = (
                f"replay buffer {_size(self.buffer)}: {self.transitions:,} transitions "
                f"of {self.per_transition:,} bytes"
            )
            way_out = "checkpoint_buffer=false keeps the buffer out"
        else:
            buffer = "no replay buffer: checkpoint_buffer=false"
            way_out = "a resume refills the buffer"
        return (
            f"[torchrl-sosf] disk: the run folder will take about {_size(self.total)} ({buffer}; "
            f"checkpoint.pt {_size(self.checkpoint)}; logs {_size(self.logs)}; up to "
            f"{_size(self.peak)} while a checkpoint is written); {way_out}"
        )


def _state_nbytes(module: Any) -> int:
    """Bytes of ``module``'s state (each storage once, as ``torch.save`` writes it) plus
    Adam's two moments of each trainable parameter."""
    seen: dict[int, int] = {}
    for t in module.state_dict(keep_vars=True).values():
        if hasattr(t, "untyped_storage"):
            seen[t.untyped_storage().data_ptr()] = t.untyped_storage().nbytes()
    moments = sum(2 * p.numel() * p.element_size() for p in module.parameters() if p.requires_grad)
    return sum(seen.values()) + moments


def estimate_disk(cfg: TrainConfig, per_transition: int, loss: Any = None) -> DiskEstimate:
    """About how much disk the run folder of ``cfg`` will take, before it starts.

    The buffer part is ``min(buffer.size, collector.total_frames)`` transitions (a
    checkpoint writes the filled rows only; a run fills at most its frames) of
    ``per_transition`` bytes (what :func:`check_memory` returns: each frame once with
    ``buffer.frame_once``), or 0 with ``checkpoint_buffer=false``; the state file is
    ``loss``'s state (the model, the target parameters) plus Adam's moments; the logs
    about 1 KB per batch.

    Examples:
        >>> import torch
        >>> cfg = TrainConfig()  # Axes: a 100k buffer, 300k frames
        >>> est = estimate_disk(cfg, per_transition=200, loss=torch.nn.Linear(100, 10))
        >>> est.transitions, est.buffer, est.checkpoint  # 1,010 floats, 3 times
        (100000, 20000000, 12120)
        >>> cfg.checkpoint_buffer = False
        >>> estimate_disk(cfg, per_transition=200).buffer
        0
    """
    transitions = min(cfg.buffer.size, cfg.collector.total_frames)
    batches = -(-cfg.collector.total_frames // cfg.collector.frames_per_batch)
    return DiskEstimate(
        buffer=transitions * per_transition if cfg.checkpoint_buffer else 0,
        checkpoint=_state_nbytes(loss) if loss is not None else 0,
        logs=_FIXED_BYTES + batches * _LOG_BYTES_PER_BATCH,
        transitions=transitions,
        per_transition=per_transition,
        checkpoint_buffer=cfg.checkpoint_buffer,
    )


# -- signals ------------------------------------------------------------------------------
class RunInterrupted(KeyboardInterrupt):
    """A run stopped by ``SIGINT`` / ``SIGTERM`` after writing its final checkpoint.

    A ``KeyboardInterrupt``, so code that stops on Ctrl-C keeps doing so. ``signum``,
    ``frames``, ``output_dir`` and ``checkpoint`` say where it stopped.

    Examples:
        >>> err = RunInterrupted(signal.SIGTERM, 2048, Path("runs/a"))
        >>> err.status, err.checkpoint.as_posix(), str(err)
        (143, 'runs/a/checkpoint.pt', 'interrupted by SIGTERM at frame 2,048')
    """

    def __init__(self, signum: int, frames: int, output_dir: Path) -> None:
        self.signum, self.frames, self.output_dir = int(signum), frames, Path(output_dir)
        self.checkpoint = self.output_dir / "checkpoint.pt"
        self.status = 128 + self.signum  # the shell's status for a process ended by it
        super().__init__(f"interrupted by {signal.Signals(signum).name} at frame {frames:,}")


class StopSignals:
    """While active, ``SIGINT`` / ``SIGTERM`` only set :attr:`signum` (the loop then stops
    after its batch); a second one raises ``KeyboardInterrupt`` at once. Outside the main
    thread it does nothing (Python delivers signals there only).

    Examples:
        >>> import time
        >>> with StopSignals() as stop:
        ...     os.kill(os.getpid(), signal.SIGTERM)
        ...     time.sleep(0.1)  # doctest: +NORMALIZE_WHITESPACE
        [torchrl-sosf] SIGTERM: stopping after this batch with a checkpoint (again: stop at
        once, without one)
        >>> stop.signum == signal.SIGTERM
        True
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.signum: int | None = None
        self._old: dict[int, Any] = {}

    def _handle(self, signum: int, frame: Any) -> None:
        if self.signum is not None:  # the second one: stop now
            self._restore()
            raise KeyboardInterrupt
        self.signum = signum
        tqdm.write(
            f"[torchrl-sosf] {signal.Signals(signum).name}: stopping after this batch with a "
            "checkpoint (again: stop at once, without one)"
        )

    def _restore(self) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old = {}

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        self._restore()


# -- train.log ---------------------------------------------------------------------------
def say(message: str) -> None:
    """Prints ``message`` above the progress bar and adds it to the run's ``train.log``.

    Examples:
        >>> say("[torchrl-sosf] hello")
        [torchrl-sosf] hello
    """
    tqdm.write(message)
    _LOG.info(message)


class _TqdmHandler(logging.Handler):
    def emit(self, record: logging.LogRecord) -> None:
        try:
            tqdm.write(self.format(record))
        except Exception:  # noqa: BLE001 - logging must never stop a run
            self.handleError(record)


class RunLog:
    """``train.log`` in ``folder`` for the run's messages (:func:`say`) and TorchRL's log;
    with ``progress``, TorchRL's console lines go above the bar, without colour codes.

    Examples:
        >>> import tempfile
        >>> d = Path(tempfile.mkdtemp())
        >>> with RunLog(d, progress=False):
        ...     say("[torchrl-sosf] started")
        [torchrl-sosf] started
        >>> (d / "train.log").read_text().split(" ", 1)[1]  # after the time
        '[torchrl-sosf] started\\n'
    """

    def __init__(self, folder: Path, progress: bool) -> None:
        self.folder, self.progress = Path(folder), progress
        self._file: logging.Handler | None = None
        self._swapped: list[logging.Handler] = []
        self._tqdm: logging.Handler | None = None

    def __enter__(self) -> RunLog:
        self.folder.mkdir(parents=True, exist_ok=True)
        self._file = logging.FileHandler(self.folder / "train.log", encoding="utf-8")
        self._file.setFormatter(logging.Formatter("%(asctime)s %(message)s", "%H:%M:%S"))
        torchrl = logging.getLogger("torchrl")
        for logger in (_LOG, torchrl):
            logger.disabled = False  # a logging config (Hydra's "disabled") may have
            logger.addHandler(self._file)
        if self.progress:
            self._swapped = [
                h
                for h in torchrl.handlers
                if isinstance(h, logging.StreamHandler) and not isinstance(h, logging.FileHandler)
            ]
            for h in self._swapped:
                torchrl.removeHandler(h)
            self._tqdm = _TqdmHandler(level=self._swapped[0].level if self._swapped else 0)
            self._tqdm.setFormatter(logging.Formatter("[torchrl] %(message)s"))
            torchrl.addHandler(self._tqdm)
        return self

    def __exit__(self, *exc) -> None:
        torchrl = logging.getLogger("torchrl")
        if self._tqdm is not None:
            torchrl.removeHandler(self._tqdm)
        for h in self._swapped:
            torchrl.addHandler(h)
        for logger in (_LOG, torchrl):
            logger.removeHandler(self._file)
        if self._file is not None:
            self._file.close()
