"""Files: quaternion tables (CSV, NPY) and versioned JSON model files.

Quaternion files name their columns: a CSV header must contain ``qx, qy,
qz, qw`` (any order, other columns ignored); an ``.npy`` holds an ``(n, 4)``
array, scalar-last unless ``scalar_first=True``. Model files are JSON, never
pickle. Everything we write goes through :func:`atomic_write`.
"""

from __future__ import annotations

import contextlib
import csv
import io as _io
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from . import __version__, _core
from .errors import DataFileError, ModelFileError

__all__ = [
    "read_quaternions",
    "write_quaternions_csv",
    "save_model",
    "load_model",
    "atomic_write",
    "MODEL_FORMAT",
    "MODEL_SCHEMA_VERSION",
    "QUAT_COLUMNS",
]

MODEL_FORMAT = "jointsom-model"
MODEL_SCHEMA_VERSION = 1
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
        with os.fdopen(fd, mode, **kwargs) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


# -- quaternion tables --------------------------------------------------------------


def read_quaternions(path, *, scalar_first: bool = False) -> np.ndarray:
    """Read an ``(n, 4)`` float array of quaternions from ``.npy`` or ``.csv``.

    CSV: a header naming ``qx, qy, qz, qw`` (any order) is required; the
    result is scalar-last ``(x, y, z, w)``. NPY: an ``(n, 4)`` numeric
    array, returned in the order stored (pass ``scalar_first`` on to the
    functions that use it). Values are not checked here beyond being
    numbers; the functions that take quaternions check them.

    Raises
    ------
    DataFileError
        Unknown suffix, missing columns, non-numeric cells, bad shape.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npy":
        try:
            arr = np.load(path, allow_pickle=False)
        except ValueError as exc:
            raise DataFileError(f"{path}: not a numeric .npy array ({exc}).") from None
        if arr.ndim != 2 or arr.shape[1] != 4 or arr.dtype.kind not in "iuf":
            raise DataFileError(
                f"{path}: expected a numeric array of shape (n, 4), got dtype {arr.dtype} and shape {arr.shape}."
            )
        return np.ascontiguousarray(arr, dtype=np.float64)
    if suffix == ".csv":
        return _read_csv(path)
    raise DataFileError(f"{path}: unknown file type {suffix!r}; expected .csv (with columns qx,qy,qz,qw) or .npy.")


def _read_csv(path: Path) -> np.ndarray:
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None:
            raise DataFileError(f"{path}: the file is empty; expected a header line naming qx,qy,qz,qw.")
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
    Floats are written with ``repr`` precision (exact round trip)."""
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


def save_model(model, path) -> None:
    """Write a fitted :class:`QuaternionSOM` as versioned JSON, atomically."""
    som = model._fitted()
    params = model.get_params()
    params.pop("progress")
    params.pop("random_state")
    rows, cols, layers = som.shape
    doc = {
        "format": MODEL_FORMAT,
        "schema_version": MODEL_SCHEMA_VERSION,
        "model": "QuaternionSOM",
        "written_by": f"jointsom {__version__}",
        "quaternion_order": "xyzw",
        "params": params,
        "lattice": {"rows": rows, "cols": cols, "layers": layers},
        "prototypes": som.prototypes().tolist(),
        "training": {
            "seed": model.seed_,
            "n_epochs": model.n_epochs_,
            "converged": model.converged_,
            "n_train": model.n_train_,
            "fit_seconds": model.fit_seconds_,
        },
    }
    text = json.dumps(doc, indent=1, allow_nan=False)
    with atomic_write(path, "w", encoding="utf-8") as f:
        f.write(text)
        f.write("\n")


def _field(doc, key, path, where=""):
    if not isinstance(doc, dict) or key not in doc:
        raise ModelFileError(f"{path}: missing field `{where}{key}`; the file is not a complete jointsom model.")
    return doc[key]


def _typed(value, types, name, path, what):
    if isinstance(value, bool) and bool not in types or not isinstance(value, types):
        raise ModelFileError(f"{path}: field `{name}` is {value!r}; expected {what}.")
    return value


def load_model(path):
    """Read a model file written by :func:`save_model`.

    Every field is checked: format and schema version, parameters, lattice,
    and a prototype array of shape (rows * cols * layers, 4) of finite
    numbers. The error names the broken field.

    Raises
    ------
    ModelFileError
    """
    from .som import SCHEDULE_FIELDS, QuaternionSOM

    path = Path(path)
    size = path.stat().st_size
    if size > MAX_MODEL_BYTES:
        raise ModelFileError(f"{path}: {size} bytes is larger than the {MAX_MODEL_BYTES}-byte limit for model files.")
    try:
        with open(path, encoding="utf-8") as f:
            doc = json.load(f, parse_constant=_reject_constant)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ModelFileError(f"{path}: not valid JSON ({exc}).") from None
    if not isinstance(doc, dict):
        raise ModelFileError(f"{path}: expected a JSON object at the top level, got {type(doc).__name__}.")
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
    if kind != "QuaternionSOM":
        raise ModelFileError(f"{path}: field `model` is {kind!r}; expected 'QuaternionSOM'.")
    if _field(doc, "quaternion_order", path) != "xyzw":
        raise ModelFileError(f"{path}: field `quaternion_order` is {doc['quaternion_order']!r}; expected 'xyzw'.")

    params = _field(doc, "params", path)
    _typed(params, (dict,), "params", path, "an object")
    kwargs = {}
    for k in (*SCHEDULE_FIELDS, "max_epochs", "init_range"):
        v = _field(params, k, path, "params.")
        kind_ = (int,) if k.endswith("period") or k == "max_epochs" else (int, float)
        kwargs[k] = _typed(v, kind_, f"params.{k}", path, "an integer" if kind_ == (int,) else "a number")
    kwargs["sign"] = _typed(_field(params, "sign", path, "params."), (str,), "params.sign", path, "'nearest' or 'strict'")
    kwargs["align_signs"] = _typed(_field(params, "align_signs", path, "params."), (bool,), "params.align_signs", path, "true or false")

    lattice = _typed(_field(doc, "lattice", path), (dict,), "lattice", path, "an object")
    shape = []
    for k in ("rows", "cols", "layers"):
        v = _typed(_field(lattice, k, path, "lattice."), (int,), f"lattice.{k}", path, "an integer >= 1")
        if v < 1:
            raise ModelFileError(f"{path}: field `lattice.{k}` is {v}; expected an integer >= 1.")
        shape.append(v)
    n_nodes = math.prod(shape)
    protos = _field(doc, "prototypes", path)
    try:
        arr = np.asarray(protos, dtype=np.float64)
    except (TypeError, ValueError):
        raise ModelFileError(
            f"{path}: field `prototypes` is not a rectangular array of numbers; expected {n_nodes} rows of 4."
        ) from None
    if arr.shape != (n_nodes, 4):
        raise ModelFileError(
            f"{path}: field `prototypes` has shape {arr.shape}; expected ({n_nodes}, 4) for a "
            f"{shape[0]} x {shape[1]} x {shape[2]} lattice."
        )
    if not np.isfinite(arr).all():
        raise ModelFileError(f"{path}: field `prototypes` holds non-finite numbers; expected finite weights.")

    training = _typed(_field(doc, "training", path), (dict,), "training", path, "an object")
    seed = _typed(_field(training, "seed", path, "training."), (int,), "training.seed", path, "an integer")
    n_epochs = _typed(_field(training, "n_epochs", path, "training."), (int,), "training.n_epochs", path, "an integer")
    converged = _typed(_field(training, "converged", path, "training."), (bool,), "training.converged", path, "true or false")
    n_train = _typed(_field(training, "n_train", path, "training."), (int,), "training.n_train", path, "an integer")
    seconds = _typed(_field(training, "fit_seconds", path, "training."), (int, float), "training.fit_seconds", path, "a number")

    try:
        model = QuaternionSOM(shape[0], shape[1], shape[2], **kwargs, random_state=seed)
        model._checked_params()
        model._som = _core.Som(tuple(shape), np.ascontiguousarray(arr))
    except ValueError as exc:
        raise ModelFileError(f"{path}: {exc}") from None
    model.seed_ = seed
    model.n_epochs_ = n_epochs
    model.converged_ = converged
    model.n_train_ = n_train
    model.fit_seconds_ = float(seconds)
    model.n_features_in_ = 4
    model.training_winners_ = None
    return model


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
