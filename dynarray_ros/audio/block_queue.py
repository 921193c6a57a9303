# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The hand-over of captured audio blocks from the PortAudio callback to the thread that stamps them.

The callback runs on PortAudio's real-time thread: :meth:`BlockQueue.callback` only copies the block and
its times into a bounded queue and never blocks (a full queue drops the block and counts it). Each block
carries the *generation* of the stream that captured it, so blocks left over from a stream that was
closed are recognised and skipped after a re-open.
"""

from dataclasses import dataclass
import queue
import time
from typing import Optional

import numpy as np


@dataclass(frozen=True)
class CapturedBlock:
    """
    One block as the callback received it.

    Attributes
    ----------
    generation : int
        Stream the block belongs to (see :meth:`BlockQueue.start_stream`).
    samples : ndarray (frames, channels) float32
        The block, copied out of PortAudio's buffer.
    index : int
        Sample index of the first sample since the stream was opened.
    frames : int
        Samples per channel.
    adc_time : float
        PortAudio ``inputBufferAdcTime``, s on the stream clock; 0 when the host does not report it.
    callback_time : float
        PortAudio ``currentTime`` at the callback, s on the stream clock; 0 when not reported.
    arrival_ns : int
        ``time.monotonic_ns()`` when the callback ran.
    overflow : bool
        PortAudio flagged an input overflow (samples lost before this block).

    """

    generation: int
    samples: np.ndarray
    index: int
    frames: int
    adc_time: float
    callback_time: float
    arrival_ns: int
    overflow: bool


class BlockQueue:
    """
    Bounded queue of :class:`CapturedBlock` filled by the PortAudio callback.

    Parameters
    ----------
    maxsize : int
        Blocks held before the callback starts dropping them.

    """

    def __init__(self, maxsize: int):
        self._queue = queue.Queue(maxsize=int(maxsize))
        self.generation = 0
        self._index = 0
        self.full_events = 0

    def start_stream(self) -> int:
        """Begin a new stream generation (sample indices restart at 0); return its number."""
        self.generation += 1
        self._index = 0
        return self.generation

    def callback(self, indata, frames, time_info, status) -> None:
        """Copy the block and enqueue it, never blocking (the PortAudio stream callback)."""
        index = self._index
        self._index += frames
        block = CapturedBlock(self.generation, indata.copy(), index, frames, time_info.inputBufferAdcTime,
                              time_info.currentTime, time.monotonic_ns(), bool(status.input_overflow))
        try:
            self._queue.put_nowait(block)
        except queue.Full:
            self.full_events += 1

    def get(self, timeout_s: float) -> Optional[CapturedBlock]:
        """Next block, or None when none arrived within ``timeout_s``."""
        try:
            return self._queue.get(timeout=timeout_s)
        except queue.Empty:
            return None

    def depth(self) -> int:
        """Blocks waiting now."""
        return self._queue.qsize()
