"""Array blobs: ``np.savez_compressed`` archives with a SHA-256 checksum.

Records are dicts of equally long numeric arrays (first axis = samples at 1 kHz). They are
stored exactly as encoded here; the checksum covers the stored bytes, so a changed or
truncated blob is detected on load (``RecordCorruptError``). Any npz decodes, so records
stored by older versions (every field float64) stay readable.

Precision of stored episode records (:func:`stored_record`). float64 carries ~16
significant digits, float32 ~7 (relative spacing 2**-24 = 6e-8). An episode's 1 kHz record
keeps as float64 only the fields a resumed session reads back into the policy update
(``persist.restore``: ``t``, ``patient_pos``, ``f_ext_therapist``), so a session resumed
after a restart repeats the uninterrupted run bit for bit. Every other float64 field is
stored as float32; at the magnitudes of this testbed the rounding is at most
6e-8 m for positions (|x| <= 1 m), 1.2e-7 m/s for velocities (<= 2 m/s), 6e-6 N for forces
(<= 100 N), 1.2e-4 N/m for the stiffness (<= 2000 N/m) and 1.9e-7 rad for joint angles
(<= pi): far below the simulation's own error and below what any real encoder or
force sensor resolves. The episode's metrics are computed from the float64 record before it
is stored (they do not change), and so are its safety incidents. A 10 s episode takes
1.8 MB instead of 3.3 MB.
"""

from __future__ import annotations

import hashlib
import io
import zipfile
from collections.abc import Mapping

import numpy as np

ArrayDict = dict[str, np.ndarray]


#: Episode-record fields stored at full precision (the rest of the float64 fields: float32).
EXACT_FIELDS = frozenset({"t", "patient_pos", "f_ext_therapist"})


class RecordUnavailableError(Exception):
    """A stored record cannot be read (corrupt, or pruned by the retention policy)."""


class RecordCorruptError(RecordUnavailableError):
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


def stored_record(record: Mapping[str, np.ndarray]) -> ArrayDict:
    """An episode record as it is stored: float64 fields outside EXACT_FIELDS as float32
    (see the module docstring for the precision argument); others unchanged."""
    out: ArrayDict = {}
    for name, value in record.items():
        array = np.asarray(value)
        narrow = array.dtype == np.float64 and name not in EXACT_FIELDS
        out[name] = array.astype(np.float32) if narrow else array
    return out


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
