"""Files: quaternion tables (CSV, NPY), versioned JSON model files and
append-only result logs.

Quaternion files name their columns: a CSV header must contain ``qx, qy,
qz, qw`` (any order, other columns ignored); an ``.npy`` holds an ``(n, 4)``
array, scalar-last unless ``scalar_first=True``. Model files are JSON, never
pickle: a head (format, schema version, model kind, quaternion order) and
the body the model's own ``to_dict()`` gives; reading dispatches on the
``model`` field to that class's ``from_dict()``. The model classes register
themselves (:func:`register_model`), so this module imports none of them.
Everything we write goes through :func:`atomic_write`.
"""

from __future__ import annotations

import contextlib
import csv
import io as _io
import json
import os
import tempfile
import warnings
from pathlib import Path

import numpy as np

from ._schema import MODEL_FORMAT, MODEL_SCHEMA_VERSION
from ._schema import field as _field
from ._version import __version__
from .errors import DataFileError, ModelFileError, NotAModelError

__all__ = [
    "read_quaternions",
    "write_quaternions_csv",
    "save_model",
    "load_model",
    "atomic_write",
    "register_model",
    "SavedModel",
    "MODEL_FORMAT",
    "MODEL_SCHEMA_VERSION",
    "QUAT_COLUMNS",
]

#: Column names of quaternion tables, scalar-last.
QUAT_COLUMNS = ("qx", "qy", "qz", "qw")
#: Model files larger than this are refused before parsing.
MAX_MODEL_BYTES = 256 * 1024 * 1024


@contextlib.contextmanager
def atomic_write(path, mode="w", **kwargs):
    """Write ``path`` via a temporary file in the same folder, flushed and
    fsynced, then renamed over it: readers (and a crash at any moment) see
    either the old file or the complete new one."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise FileNotFoundError(f"Cannot write {path}: folder {folder} does not exist.")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    try:
        # mkstemp makes the file private (0600); give it the mode a plain
        # open() would (or the replaced file's).
        try:
            mode_bits = path.stat().st_mode & 0o777
        except FileNotFoundError:
            mode_bits = 0o666 & ~_umask()
        os.chmod(tmp, mode_bits)
        with os.fdopen(fd, mode, **kwargs) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# -- quaternion tables --------------------------------------------------------------


def read_quaternions(path, *, scalar_first: bool = False) -> np.ndarray:
    """Read an ``(n, 4)`` float array of quaternions from ``.npy`` or ``.csv``.

    CSV: a header naming ``qx, qy, qz, qw`` (any order) is required; the
    result is scalar-last ``(x, y, z, w)``. NPY: an ``(n, 4)`` numeric
    array, returned in the order stored (pass ``scalar_first`` on to the
    functions that use it). Values are not checked here beyond being
    numbers; the functions that take quaternions check them.

    ``scalar_first`` is accepted for symmetry with the writers and does
    not change the result: neither format is reordered here.

    Raises
    ------
    DataFileError
        Unknown suffix, missing columns, non-numeric cells, bad shape.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npy":
        if path.stat().st_size == 0:
            raise DataFileError(f"{path}: the file is empty; expected a .npy array of shape (n, 4).")
        try:
            with warnings.catch_warnings():
                # numpy's header parser warns on garbled literals before failing.
                warnings.simplefilter("ignore", SyntaxWarning)
                warnings.simplefilter("ignore", DeprecationWarning)
                arr = np.load(path, allow_pickle=False)
        except OSError:
            raise
        except Exception as exc:  # numpy's header parser raises many kinds (ValueError, SyntaxError, EOFError...)
            raise DataFileError(f"{path}: not a readable .npy array of numbers ({type(exc).__name__}: {exc}).") from None
        if not isinstance(arr, np.ndarray):
            raise DataFileError(f"{path}: expected one .npy array, found {type(arr).__name__}.")
        if arr.ndim != 2 or arr.shape[1] != 4 or arr.dtype.kind not in "iuf":
            raise DataFileError(
                f"{path}: expected a numeric array of shape (n, 4), got dtype {arr.dtype} and shape {arr.shape}."
            )
        return np.ascontiguousarray(arr, dtype=np.float64)
    if suffix == ".csv":
        return _read_csv(path)
    raise DataFileError(f"{path}: unknown file type {suffix!r}; expected .csv (with columns qx,qy,qz,qw) or .npy.")


def _read_csv(path: Path) -> np.ndarray:
    data = path.read_bytes()
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise DataFileError(f"{path}, line {line}: byte 0x{data[exc.start]:02x} is not UTF-8 text; "
                            "expected a CSV text file with a qx,qy,qz,qw header.") from None
    if "\x00" in text:
        raise DataFileError(f"{path}: contains NUL bytes; expected a CSV text file with a qx,qy,qz,qw header.")
    if not text.strip():
        raise DataFileError(f"{path}: the file is empty{' (only white space)' if text else ''}; "
                            "expected a header line naming qx,qy,qz,qw.")
    with _io.StringIO(text, newline="") as f:
        reader = csv.reader(f)
        header = next(reader)
        names = [h.strip().lower() for h in header]
        missing = [c for c in QUAT_COLUMNS if c not in names]
        if missing:
            raise DataFileError(
                f"{path}: the header must name the columns qx,qy,qz,qw (scalar-last); "
                f"missing {','.join(missing)}, found {','.join(h.strip() for h in header)}."
            )
        cols = [names.index(c) for c in QUAT_COLUMNS]
        rows = []
        for line_no, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            try:
                rows.append([float(row[i]) for i in cols])
            except IndexError:
                raise DataFileError(
                    f"{path}, line {line_no}: expected {len(header)} fields as in the header, got {len(row)}."
                ) from None
            except ValueError:
                bad = next(row[i] for i in cols if not _is_float(row[i]))
                raise DataFileError(f"{path}, line {line_no}: {bad!r} is not a number.") from None
    if not rows:
        raise DataFileError(f"{path}: no data rows after the header; expected at least one quaternion.")
    return np.asarray(rows, dtype=np.float64)


def _is_float(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def write_quaternions_csv(path, q, extra: dict | None = None) -> None:
    """Write quaternions (scalar-last ``(n, 4)``) as a CSV with a
    ``qx,qy,qz,qw`` header and optional extra columns, atomically.
    Floats are written with ``repr`` precision (exact round trip). A
    ``scipy.spatial.transform.Rotation`` is written as its ``as_quat()``."""
    if hasattr(q, "as_quat") and callable(q.as_quat):
        q = q.as_quat()
    q = np.asarray(q, dtype=np.float64)
    extra = extra or {}
    with atomic_write(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow([*QUAT_COLUMNS, *extra])
        cols = [np.asarray(v) for v in extra.values()]
        for i, row in enumerate(q):
            w.writerow([repr(float(x)) for x in row] + [_cell(c[i]) for c in cols])


def _cell(v):
    if isinstance(v, (np.floating, float)):
        return repr(float(v))
    if isinstance(v, (np.bool_, bool)):
        return "true" if v else "false"
    return str(v.item() if hasattr(v, "item") else v)


# -- model files ----------------------------------------------------------------------

#: The kinds of model a file may hold (its ``model`` field); schema
#: version 1 files hold the first only. (A whole rig is a skeleton file of
#: its own: :class:`jointsom.skeleton.SkeletonConstraint`.)
MODEL_KINDS = ("QuaternionSOM", "LearnedConstraint", "HingeConstraint", "SwingTwistLimit", "EulerBoxLimit")
#: The class that reads each kind, filled in by :func:`register_model`.
_MODEL_CLASSES: dict[str, type] = {}


def register_model(cls):
    """Class decorator: files whose ``model`` field is ``cls.__name__`` (one
    of :data:`MODEL_KINDS`) are read by ``cls.from_dict`` and written from
    ``cls.to_dict``."""
    if cls.__name__ not in MODEL_KINDS:
        raise TypeError(f"{cls.__name__} is not a model kind of the file format ({', '.join(MODEL_KINDS)}).")
    _MODEL_CLASSES[cls.__name__] = cls
    return cls


class SavedModel:
    """``save`` and ``load`` for a registered model class (one file per
    model, through :func:`save_model` and :func:`load_model`)."""

    def save(self, path) -> None:
        """Write the fitted model as versioned JSON, atomically (the old
        file, if any, stays until the new one is complete); the body is
        :meth:`to_dict`'s. See :func:`jointsom.io.save_model`."""
        save_model(self, path)

    @classmethod
    def load(cls, path):
        """Read a model written by :meth:`save`; every field is checked,
        and a file holding another kind of model is refused."""
        model = load_model(path)
        if not isinstance(model, cls):
            article = "an" if cls.__name__[0] in "AEIOU" else "a"
            raise ModelFileError(f"{path}: holds a {type(model).__name__}, not {article} {cls.__name__}.")
        return model


def save_model(model, path, *, metadata: dict | None = None) -> None:
    """Write a fitted :class:`QuaternionSOM` or :class:`LearnedConstraint`
    as versioned JSON, atomically. ``metadata`` (JSON-able, for example the
    source files and joint) is stored under ``"source"``."""
    if not isinstance(model, tuple(_MODEL_CLASSES.values())):
        raise TypeError(f"save_model writes {' or '.join(MODEL_KINDS)} models, got {type(model).__name__}.")
    doc = {
        "format": MODEL_FORMAT,
        "schema_version": MODEL_SCHEMA_VERSION,
        "model": type(model).__name__,
        "written_by": f"jointsom {__version__}",
        "quaternion_order": "xyzw",
        **model.to_dict(),
    }
    if metadata:
        doc["source"] = metadata
    try:
        text = json.dumps(doc, indent=1, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ModelFileError(f"cannot write {path}: the model holds a value JSON cannot store ({exc}).") from None
    with atomic_write(path, "w", encoding="utf-8") as f:
        f.write(text)
        f.write("\n")


def load_model(path):
    """Read a model file written by :func:`save_model`: a
    :class:`QuaternionSOM` or a :class:`LearnedConstraint`.

    Every field is checked: format and schema version (1 to
    :data:`MODEL_SCHEMA_VERSION` are read; version 1 files hold maps only),
    parameters, lattice, and arrays of the right shape of finite numbers.
    The error names the broken field. Source metadata, if any, is in the
    model's ``source_`` attribute.

    Raises
    ------
    ModelFileError
    NotAModelError
        A motion file (BVH, DeepMimic clip, quaternion track) in the
        model's place (a ``ModelFileError``).
    """
    path = Path(path)
    size = path.stat().st_size
    if size > MAX_MODEL_BYTES:
        raise ModelFileError(f"{path}: {size} bytes is larger than the {MAX_MODEL_BYTES}-byte limit for model files.")
    if size == 0:
        raise ModelFileError(f"{path}: the file is empty; expected {_MODEL_WHAT}.")
    try:
        with open(path, encoding="utf-8") as f:
            doc = json.load(f, parse_constant=_reject_constant)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        kind = _motion_kind(path)
        if kind:
            raise NotAModelError(f"{path}: this is a {kind}, not a jointsom model; expected {_MODEL_WHAT}.",
                                 kind=kind) from None
        raise ModelFileError(f"{path}: not valid JSON ({exc}).") from None
    except RecursionError:
        raise ModelFileError(f"{path}: nested too deeply to be a jointsom model.") from None
    if not isinstance(doc, dict):
        raise ModelFileError(f"{path}: expected a JSON object at the top level, got {type(doc).__name__}.")
    if "format" not in doc and isinstance(doc.get("Frames"), list):
        kind = "DeepMimic motion clip"
        raise NotAModelError(f"{path}: this is a {kind}, not a jointsom model; expected {_MODEL_WHAT}.", kind=kind)
    if _field(doc, "format", path) != MODEL_FORMAT:
        raise ModelFileError(f"{path}: field `format` is {doc['format']!r}; expected {MODEL_FORMAT!r}.")
    version = _field(doc, "schema_version", path)
    if isinstance(version, bool) or not isinstance(version, int):
        raise ModelFileError(f"{path}: field `schema_version` is {version!r}; expected an integer.")
    if version > MODEL_SCHEMA_VERSION:
        raise ModelFileError(
            f"{path}: schema_version {version} is newer than this jointsom {__version__} reads "
            f"(up to {MODEL_SCHEMA_VERSION}); upgrade jointsom to load it."
        )
    if version < 1:
        raise ModelFileError(f"{path}: schema_version {version} is not a version jointsom ever wrote (1 to {MODEL_SCHEMA_VERSION}).")
    kind = _field(doc, "model", path)
    allowed = MODEL_KINDS if version >= 2 else MODEL_KINDS[:1]
    if kind not in allowed:
        raise ModelFileError(f"{path}: field `model` is {kind!r}; expected one of {', '.join(map(repr, allowed))} "
                             f"(schema version {version}).")
    if _field(doc, "quaternion_order", path) != "xyzw":
        raise ModelFileError(f"{path}: field `quaternion_order` is {doc['quaternion_order']!r}; expected 'xyzw'.")
    model = _MODEL_CLASSES[kind].from_dict(doc, schema_version=version, path=path)
    source = doc.get("source")
    model.source_ = source if isinstance(source, dict) else None
    return model


_MODEL_WHAT = "a jointsom model (the JSON file that `jointsom fit`, `jointsom fit-motion` or .save() writes)"


def _motion_kind(path: Path) -> str | None:
    """What a file that is not model JSON looks like, if it is a motion
    file: from its first bytes, else from its suffix."""
    with open(path, "rb") as f:
        head = f.read(4096)
    first = head.lstrip(b"\xef\xbb\xbf \t\r\n").split(None, 1)[:1]
    if first == [b"HIERARCHY"]:
        return "BVH motion file"
    if head.startswith(b"\x93NUMPY"):
        return "NPY quaternion track"
    line = head.lstrip(b"\xef\xbb\xbf").split(b"\n", 1)[0].lower()
    if all(c in line for c in (b"qx", b"qy", b"qz", b"qw")):
        return "CSV quaternion track"
    return {".bvh": "BVH motion file", ".npy": "NPY quaternion track", ".csv": "CSV quaternion track"}.get(
        path.suffix.lower())


def _reject_constant(name):
    raise ModelFileError(f"model files hold finite numbers only; found {name}.")


# -- append-only result logs ------------------------------------------------------------


class CsvLog:
    """An append-only CSV of results with a fixed header.

    Each row is written, flushed and fsynced as soon as it comes, so an
    interrupted sweep keeps every finished row. A torn last line (the
    process killed mid-write) is dropped by :meth:`read_rows` and cut off
    before anything new is appended.
    """

    def __init__(self, path, fields):
        self.path = Path(path)
        self.fields = tuple(fields)
        self._f = None

    def read_rows(self) -> list[dict]:
        """The complete rows already in the file (none if it does not exist)."""
        if not self.path.exists():
            return []
        data = self.path.read_bytes()
        end = data.rfind(b"\n") + 1
        text = data[:end].decode("utf-8")
        reader = csv.DictReader(_io.StringIO(text))
        if reader.fieldnames is None:
            return []
        if tuple(reader.fieldnames) != self.fields:
            raise DataFileError(
                f"{self.path}: its header does not match this version's columns "
                f"(expected {','.join(self.fields)}); move it away or choose another output folder."
            )
        rows = []
        for line_no, row in enumerate(reader, start=2):
            if None in row or any(v is None for v in row.values()):
                raise DataFileError(f"{self.path}, line {line_no}: expected {len(self.fields)} fields.")
            rows.append(row)
        return rows

    def open(self):
        """Open for appending; writes the header to a new or empty file."""
        exists = self.path.exists() and self.path.stat().st_size > 0
        if exists:
            data = self.path.read_bytes()
            end = data.rfind(b"\n") + 1
            if end != len(data):  # torn last line
                with open(self.path, "r+b") as f:
                    f.truncate(end)
            exists = end > 0
        self._f = open(self.path, "a", newline="", encoding="utf-8")
        self._w = csv.DictWriter(self._f, fieldnames=self.fields, extrasaction="raise")
        if not exists:
            self._w.writeheader()
            self._sync()
        return self

    def append(self, row: dict):
        self._w.writerow({k: _csv_value(row.get(k)) for k in self.fields})
        self._sync()

    def _sync(self):
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self):
        if self._f is not None:
            self._f.close()
            self._f = None

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.close()


def _csv_value(v):
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    return str(v)
