"""WAV (``scipy.io.wavfile``) -> :class:`Source`.

Channels are named ``1``, ``2``, ... (1-based; ``left``/``right`` also name 1 and 2). Values are the samples
as stored: integer PCM counts (8-bit unsigned, 16/24/32-bit signed) or floats (nominally ±1) — a WAV has no
physical units, so every ``--map`` entry must give UNIT and the FACTOR that turns the stored value into it
(``accel=1:g*0.000153`` for a full scale of ±5 g in 16 bits). The rate is the file's; a rate whose period
is not a whole number of ns (44.1 kHz, 48 kHz) is resampled to the rig clock. Metadata: rate, sample
format, channel count. Limits: the data is read into memory (a memory map for uncompressed PCM); no
compressed (non-PCM) WAVs.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from labrig.errors import ImportFileError

from .core import Source


def read_wav(path: str | Path) -> Source:
    """Read a WAV file into a :class:`Source`."""
    from scipy.io import wavfile

    path = Path(path)
    try:
        rate, data = wavfile.read(path, mmap=False)
    except (OSError, ValueError, EOFError) as exc:
        raise ImportFileError(f"{path}: not a readable WAV file ({' '.join(str(exc).split())})") from None
    if data.ndim == 1:
        data = data[:, None]
    columns = {str(j + 1): np.asarray(data[:, j], dtype=np.float64) for j in range(data.shape[1])}
    aliases = {"left": "1", "right": "2"} if data.shape[1] == 2 else {}
    meta = {"rate_Hz": int(rate), "sample_format": data.dtype.name, "channels": int(data.shape[1]),
            "frames": int(data.shape[0])}
    return Source(path=path, format="wav", columns=columns, sample_period_s=1.0 / float(rate), metadata=meta,
                  aliases=aliases)
