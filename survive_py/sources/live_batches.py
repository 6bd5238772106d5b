"""A live frame source in the batch form the decoder's fast path takes: what has arrived, as a
``FrameBatch`` of interrupt frames plus ``(frame index, RawFrame)`` for control exchanges and failed
transfers, exactly what ``UsbmonCapture.batches`` yields for a file.  Frame indices count the
frames in arrival order (the order key of the events)."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from decoder.frames import Direction, FrameBatch, RawFrame, TransferType


def frames_to_batch(frames: list[RawFrame], first_index: int) -> tuple[FrameBatch, list[tuple[int, RawFrame]]]:
    """The batch form of ``frames`` (arrival order), indexed from ``first_index``."""
    controls: list[tuple[int, RawFrame]] = []
    data: list[bytes] = []
    keys: list[str] = []
    key_ix: dict[str, int] = {}
    dev: list[int] = []
    ep: list[int] = []
    times: list[float] = []
    idx: list[int] = []
    for i, f in enumerate(frames):
        if f.transfer != TransferType.INTERRUPT or f.status != 0:
            controls.append((first_index + i, f))
            continue
        if f.direction != Direction.IN or not f.data:
            continue
        k = key_ix.get(f.device)
        if k is None:
            k = key_ix[f.device] = len(keys)
            keys.append(f.device)
        dev.append(k)
        ep.append(f.endpoint | 0x80)
        data.append(f.data)
        times.append(f.host_time_s)
        idx.append(first_index + i)
    n = len(data)
    if not n:
        return FrameBatch.empty(), controls
    lens = np.fromiter((len(d) for d in data), np.int64, n)
    off = np.zeros(n, np.int64)
    np.cumsum(lens[:-1], out=off[1:])
    buf = np.frombuffer(b"".join(data), np.uint8).copy()
    return (FrameBatch(buf, keys, np.array(dev, np.int32), np.array(ep, np.int16), off, lens, np.array(times),
                       np.full(n, -1, np.int64), np.array(idx, np.int64), np.zeros(n, np.int32)), controls)


class LiveFrameReader:
    """``batches()`` over a live source with ``poll(timeout_s)`` and ``ended`` (``UsbLiveSource``);
    the reader side of ``survive_py.pipeline.Capture`` for live devices.  ``tap`` sees every frame
    (``survive-py record`` writes them so)."""

    def __init__(self, source, poll_s: float = 0.02, tap=None) -> None:
        self.source = source
        self.tap = tap  # called with each polled list of frames before decoding (the recorder)
        self.poll_s = poll_s
        self.first_time_s: float | None = None
        self.last_time_s: float | None = None
        self.bytes_read = 0
        self.frames = 0
        self.stopped = False

    def stop(self) -> None:
        """End the iteration after the current batch (the source is closed by its owner)."""
        self.stopped = True

    def batches(self) -> Iterator[tuple[FrameBatch, list[tuple[int, RawFrame]]]]:
        src = self.source
        while not self.stopped:
            ended = src.ended
            frames = src.poll(self.poll_s)
            if not frames:
                if ended:
                    return
                continue
            if self.first_time_s is None:
                self.first_time_s = frames[0].host_time_s
            self.last_time_s = frames[-1].host_time_s
            self.bytes_read += sum(len(f.data) for f in frames)
            if self.tap is not None:
                self.tap(frames)
            out = frames_to_batch(frames, self.frames)
            self.frames += len(frames)
            yield out
