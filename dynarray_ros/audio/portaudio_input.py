# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The PortAudio input device: opened, closed and re-discovered.

sounddevice is imported only when a device is opened, so a host without PortAudio gets a clear error that
the capture loop reports and retries instead of an import failure at start-up.
"""

from typing import Callable


class PortAudioInput:
    """
    Opens float32 input streams on one PortAudio device.

    Parameters
    ----------
    device : int, str or None
        As returned by :func:`~dynarray_ros.audio.capture_settings.parse_device`.
    channels : int
        Channels to open.
    sample_rate : float
        Hz.
    blocksize : int
        Samples per callback.
    latency : str or float
        As returned by :func:`~dynarray_ros.audio.capture_settings.parse_latency`.

    """

    def __init__(self, device, channels: int, sample_rate: float, blocksize: int, latency):
        self.device = device
        self.channels = int(channels)
        self.sample_rate = float(sample_rate)
        self.blocksize = int(blocksize)
        self.latency = latency

    def open(self, callback: Callable):
        """Open and start a stream delivering blocks to ``callback``; return the sounddevice InputStream."""
        import sounddevice as sd
        stream = sd.InputStream(samplerate=self.sample_rate, blocksize=self.blocksize, device=self.device,
                                channels=self.channels, dtype='float32', latency=self.latency,
                                callback=callback)
        try:
            stream.start()
        except Exception:  # noqa: B902 - PortAudio/sounddevice raise assorted types
            stream.close(ignore_errors=True)
            raise
        return stream

    def device_name(self, stream) -> str:
        """Return the name PortAudio gives the device of an open ``stream``."""
        import sounddevice as sd
        return sd.query_devices(stream.device)['name']

    @staticmethod
    def close(stream) -> None:
        """Stop and close ``stream`` at once (blocks still in PortAudio's buffers are discarded)."""
        stream.abort(ignore_errors=True)
        stream.close(ignore_errors=True)

    @staticmethod
    def rescan() -> None:
        """Re-initialise PortAudio: it enumerates devices only then, so a re-plugged device appears."""
        import sounddevice as sd
        sd._terminate()
        sd._initialize()
