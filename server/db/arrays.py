"""Array blobs: ``np.savez_compressed`` archives with a SHA-256 checksum.

Records are dicts of equally long numeric arrays (first axis = samples at 1 kHz). They are
stored exactly as encoded here; the checksum covers the stored bytes, so a changed or
truncated blob is detected on load (``RecordCorruptError``).
"""

from __future__ import annotations

import hashlib
import io
import zipfile
from collections.abc import Mapping

import numpy as np

ArrayDict = dict[str, np.ndarray]


class RecordCorruptError(Exception):
    """A stored blob does not match its checksum or cannot be decoded."""


class RecordShapeError(ValueError):
    """A record's arrays are not equally long numeric arrays."""


def sha256_hex(blob: bytes) -> str:
    """Hex SHA-256 digest of ``blob``."""
    return hashlib.sha256(blob).hexdigest()


def encode_arrays(arrays: Mapping[str, np.ndarray]) -> bytes:
    """Compress ``arrays`` into npz bytes (no pickled objects)."""
    buffer = io.BytesIO()
    np.savez_compressed(buffer, allow_pickle=False, **{k: np.asarray(v) for k, v in arrays.items()})
    return buffer.getvalue()


def decode_arrays(blob: bytes, expected_sha256: str | None = None) -> ArrayDict:
    """Decode npz bytes, first verifying ``expected_sha256`` when given."""
    if expected_sha256 is not None and sha256_hex(blob) != expected_sha256:
        raise RecordCorruptError("stored array blob does not match its SHA-256 checksum")
    try:
        with np.load(io.BytesIO(blob), allow_pickle=False) as archive:
            return {name: archive[name] for name in archive.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise RecordCorruptError(f"stored array blob cannot be decoded: {exc}") from exc


def validate_record(record: Mapping[str, np.ndarray]) -> int:
    """Check a record is non-empty, numeric, finite-shaped and equally long; returns T."""
    if not record:
        raise RecordShapeError("record has no arrays")
    lengths: dict[str, int] = {}
    for name, value in record.items():
        array = np.asarray(value)
        if not name.isidentifier():
            raise RecordShapeError(f"record field {name!r} is not an identifier")
        if array.ndim == 0:
            raise RecordShapeError(f"record field {name!r} is a scalar; expected shape (T, ...)")
        if array.dtype.kind not in "biuf":
            raise RecordShapeError(
                f"record field {name!r} has dtype {array.dtype}; expected numbers"
            )
        lengths[name] = array.shape[0]
    if len(set(lengths.values())) != 1:
        raise RecordShapeError(f"record fields differ in length (first axis): {lengths}")
    return next(iter(lengths.values()))
