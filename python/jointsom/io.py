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
import warnings
from pathlib import Path

import numpy as np

from . import __version__, _core
from ._validation import UNIT_TOL
from .errors import DataFileError, ModelFileError, NotAModelError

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
#: 2 added LearnedConstraint models (with their samples); version 1 files (maps) are still read.
#: 3: learned models record ``status`` ("learned" or "static"),
#: ``min_spacing``, ``static_tol``, ``n_input`` and ``spread``; ``axis`` may
#: be null; a static model has no map.
MODEL_SCHEMA_VERSION = 3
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


def _som_doc(model) -> dict:
    som = model._fitted()
    params = model.get_params()
    params.pop("progress")
    params.pop("random_state")
    rows, cols, layers = som.shape
    return {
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


def save_model(model, path, *, metadata: dict | None = None) -> None:
    """Write a fitted :class:`QuaternionSOM` or :class:`LearnedConstraint`
    as versioned JSON, atomically. ``metadata`` (JSON-able, for example the
    source files and joint) is stored under ``"source"``."""
    from .learned import LearnedConstraint

    head = {
        "format": MODEL_FORMAT,
        "schema_version": MODEL_SCHEMA_VERSION,
        "model": type(model).__name__,
        "written_by": f"jointsom {__version__}",
        "quaternion_order": "xyzw",
    }
    if isinstance(model, LearnedConstraint):
        model._fitted()
        p = model.get_params()
        doc = {
            **head,
            "status": model.status_,
            "params": {"k": p["k"], "margin": float(p["margin"]), "reach": p["reach"], "max_iter": p["max_iter"],
                       "mode": p["mode"], "axis": None if model.axis_ is None else [float(v) for v in model.axis_],
                       "min_spacing": float(p["min_spacing"]), "static_tol": float(p["static_tol"])},
            "n_input": int(model.n_input_),
            "spread": float(model.spread_),
        }
        if model.status_ == "static":
            doc["params"].update(shape=[p["rows"], p["cols"], p["layers"]], tol=float(p["tol"]),
                                 random_state=p["random_state"] if isinstance(p["random_state"], int) else None)
        else:
            doc.update(som=_som_doc(model.som_), h=model.h_, owners=model.owners_.tolist(),
                       kept=None if model.kept_ is None else model.kept_.tolist())
        doc.update(samples=model.samples_.tolist(), calibration=model.calibration_)
    else:
        doc = {**head, **_som_doc(model)}
    if metadata:
        doc["source"] = metadata
    try:
        text = json.dumps(doc, indent=1, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ModelFileError(f"cannot write {path}: the model holds a value JSON cannot store ({exc}).") from None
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


def _array(value, shape, name, path, what):
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ModelFileError(f"{path}: field `{name}` is not a rectangular array of numbers; expected {what}.") from None
    if arr.ndim != len(shape) or any(s is not None and a != s for a, s in zip(arr.shape, shape)):
        raise ModelFileError(f"{path}: field `{name}` has shape {arr.shape}; expected {what}.")
    if not np.isfinite(arr).all():
        raise ModelFileError(f"{path}: field `{name}` holds non-finite numbers; expected finite values.")
    return arr


MODEL_KINDS = ("QuaternionSOM", "LearnedConstraint")


def load_model(path):
    """Read a model file written by :func:`save_model`: a
    :class:`QuaternionSOM` or a :class:`LearnedConstraint`.

    Every field is checked: format and schema version (1 and 2 are read;
    version 1 files hold maps only), parameters, lattice, and arrays of
    the right shape of finite numbers. The error names the broken field.
    Source metadata, if any, is in the model's ``source_`` attribute.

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
    if kind == "QuaternionSOM":
        model = _som_from_doc(doc, path, "")
    else:
        model = _learned_from_doc(doc, path, version)
    source = doc.get("source")
    model.source_ = source if isinstance(source, dict) else None
    return model


def _som_from_doc(doc, path, where):
    from .som import SCHEDULE_FIELDS, QuaternionSOM

    params = _typed(_field(doc, "params", path, where), (dict,), f"{where}params", path, "an object")
    kwargs = {}
    for k in (*SCHEDULE_FIELDS, "max_epochs", "init_range"):
        v = _field(params, k, path, f"{where}params.")
        kind_ = (int,) if k.endswith("period") or k == "max_epochs" else (int, float)
        kwargs[k] = _typed(v, kind_, f"{where}params.{k}", path, "an integer" if kind_ == (int,) else "a number")
    # (`tol` came after schema version 2's first files, which lack it: 0, the paper's rule.)
    kwargs["tol"] = _typed(params.get("tol", 0.0), (int, float), f"{where}params.tol", path, "a number in [0, 1)")
    kwargs["sign"] = _typed(_field(params, "sign", path, f"{where}params."), (str,), f"{where}params.sign", path,
                            "'nearest' or 'strict'")
    kwargs["align_signs"] = _typed(_field(params, "align_signs", path, f"{where}params."), (bool,),
                                   f"{where}params.align_signs", path, "true or false")

    lattice = _typed(_field(doc, "lattice", path, where), (dict,), f"{where}lattice", path, "an object")
    shape = []
    for k in ("rows", "cols", "layers"):
        v = _typed(_field(lattice, k, path, f"{where}lattice."), (int,), f"{where}lattice.{k}", path, "an integer >= 1")
        if v < 1:
            raise ModelFileError(f"{path}: field `{where}lattice.{k}` is {v}; expected an integer >= 1.")
        shape.append(v)
    n_nodes = math.prod(shape)
    arr = _array(_field(doc, "prototypes", path, where), (n_nodes, 4), f"{where}prototypes", path,
                 f"({n_nodes}, 4) for a {shape[0]} x {shape[1]} x {shape[2]} lattice")

    training = _typed(_field(doc, "training", path, where), (dict,), f"{where}training", path, "an object")
    t = f"{where}training."
    seed = _typed(_field(training, "seed", path, t), (int,), f"{t}seed", path, "an integer")
    n_epochs = _typed(_field(training, "n_epochs", path, t), (int,), f"{t}n_epochs", path, "an integer")
    converged = _typed(_field(training, "converged", path, t), (bool,), f"{t}converged", path, "true or false")
    n_train = _typed(_field(training, "n_train", path, t), (int,), f"{t}n_train", path, "an integer")
    seconds = _typed(_field(training, "fit_seconds", path, t), (int, float), f"{t}fit_seconds", path, "a number")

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


def _learned_from_doc(doc, path, version):
    from .learned import LearnedConstraint

    status = _field(doc, "status", path) if version >= 3 else "learned"
    if status not in ("learned", "static"):
        raise ModelFileError(f"{path}: field `status` is {status!r}; expected 'learned' or 'static'.")
    params = _typed(_field(doc, "params", path), (dict,), "params", path, "an object")
    if version >= 3:
        extra = {k: _typed(_field(params, k, path, "params."), (int, float), f"params.{k}", path, "a number (degrees)")
                 for k in ("min_spacing", "static_tol")}
        n_input = _typed(_field(doc, "n_input", path), (int,), "n_input", path, "an integer")
        spread = _typed(_field(doc, "spread", path), (int, float), "spread", path, "a number (radians)")
    else:  # schema 2 kept every sample and knew no static joints
        extra, n_input, spread = {"min_spacing": 0.0}, None, None
    if status == "static":
        return _static_from_doc(doc, path, params, extra, n_input, spread)
    som = _som_from_doc(_typed(_field(doc, "som", path), (dict,), "som", path, "an object"), path, "som.")
    kw = {}
    for k in ("k", "reach", "max_iter"):
        kw[k] = _typed(_field(params, k, path, "params."), (int,), f"params.{k}", path, "an integer")
    kw["margin"] = _typed(_field(params, "margin", path, "params."), (int, float), "params.margin", path, "a number >= 0")
    kw["mode"] = _typed(_field(params, "mode", path, "params."), (str,), "params.mode", path, "'learned' or 'paper'")
    axis = _axis_field(params, path)
    samples = _samples_field(doc, path)
    owners = _field(doc, "owners", path)
    if not isinstance(owners, list) or len(owners) != len(samples) or not all(
        isinstance(o, int) and not isinstance(o, bool) and 0 <= o < len(som.prototypes_) for o in owners
    ):
        raise ModelFileError(f"{path}: field `owners` must list one node index (0 to {len(som.prototypes_) - 1}) "
                             f"per sample ({len(samples)}).")
    h = _typed(_field(doc, "h", path), (int, float), "h", path, "a number")
    cal = doc.get("calibration")
    try:
        model = LearnedConstraint(*som.shape_, **kw, **extra, axis=axis, tol=som.tol, random_state=som.seed_)
        model.axis_ = None if axis is None else np.asarray(as_axis_checked(axis))
        model._build(som, np.ascontiguousarray(samples), np.asarray(owners, dtype=np.uint32))
        model.n_input_ = len(samples) if n_input is None else n_input
        model.spread_ = _core.quat_spread(np.ascontiguousarray(samples)) if spread is None else float(spread)
        model.kept_ = np.arange(len(samples)) if n_input is None else _kept_field(doc, path, len(samples), n_input)
    except ValueError as exc:
        raise ModelFileError(f"{path}: {exc}") from None
    if not math.isclose(model.h_, h, rel_tol=1e-9, abs_tol=1e-15):
        raise ModelFileError(f"{path}: field `h` is {h!r} but the stored samples give {model.h_!r}; "
                             "the samples, owners or map were changed after the file was written.")
    model.calibration_ = cal if isinstance(cal, dict) else None
    return model


def _axis_field(params, path):
    axis = _field(params, "axis", path, "params.")
    return None if axis is None else _array(axis, (3,), "params.axis", path, "3 numbers (the rest axis) or null")


def _samples_field(doc, path):
    samples = _array(_field(doc, "samples", path), (None, 4), "samples", path, "an (n, 4) array of unit quaternions")
    if len(samples) == 0:
        raise ModelFileError(f"{path}: field `samples` is empty; expected the training orientations.")
    with np.errstate(over="ignore", invalid="ignore"):  # huge rows: norm inf, reported below
        norms = np.linalg.norm(samples, axis=1)
    if not (np.abs(norms - 1) <= UNIT_TOL).all():
        i = int(np.argmax(np.abs(norms - 1)))
        raise ModelFileError(f"{path}: field `samples` row {i} has norm {float(norms[i])!r}; expected unit quaternions "
                             f"(|norm - 1| <= {UNIT_TOL:g}).")
    return samples


def _kept_field(doc, path, n, n_input):
    kept = doc.get("kept")
    if kept is None:
        return None
    if not (isinstance(kept, list) and len(kept) == n and all(isinstance(k, int) and not isinstance(k, bool) for k in kept)
            and all(0 <= a < b for a, b in zip(kept, kept[1:])) and (not kept or 0 <= kept[0] and kept[-1] < n_input)):
        raise ModelFileError(f"{path}: field `kept` must list, ascending, which of the {n_input} input rows are the "
                             f"{n} samples.")
    return np.asarray(kept, dtype=np.intp)


def _static_from_doc(doc, path, params, extra, n_input, spread):
    """A static joint's model: its parameters and reference rotations."""
    from .learned import LearnedConstraint

    kw = {}
    for k in ("k", "reach", "max_iter"):
        kw[k] = _typed(_field(params, k, path, "params."), (int,), f"params.{k}", path, "an integer")
    kw["margin"] = _typed(_field(params, "margin", path, "params."), (int, float), "params.margin", path, "a number >= 0")
    kw["mode"] = _typed(_field(params, "mode", path, "params."), (str,), "params.mode", path, "'learned' or 'paper'")
    kw["tol"] = _typed(_field(params, "tol", path, "params."), (int, float), "params.tol", path, "a number >= 0")
    shape = _field(params, "shape", path, "params.")
    if not (isinstance(shape, list) and len(shape) == 3 and all(isinstance(v, int) and not isinstance(v, bool) for v in shape)):
        raise ModelFileError(f"{path}: field `params.shape` is {shape!r}; expected [rows, cols, layers].")
    seed = params.get("random_state")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        raise ModelFileError(f"{path}: field `params.random_state` is {seed!r}; expected an integer or null.")
    axis = _axis_field(params, path)
    samples = _samples_field(doc, path)
    try:
        model = LearnedConstraint(*shape, **kw, **extra, axis=axis, random_state=seed)
        model.axis_ = None if axis is None else np.asarray(as_axis_checked(axis))
        tol = float(np.radians(model.static_tol))
        model._set_static(_core.StaticJoint(np.ascontiguousarray(samples), tol))
    except ValueError as exc:
        raise ModelFileError(f"{path}: {exc}") from None
    if len(model.samples_) != len(samples):
        raise ModelFileError(f"{path}: field `samples` holds rotations within static_tol / 10 of each other; "
                             "the file was changed after it was written.")
    model.n_input_, model.spread_, model.kept_ = n_input, float(spread), None
    cal = doc.get("calibration")
    model.calibration_ = cal if isinstance(cal, dict) else None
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


def as_axis_checked(axis):
    from ._validation import as_axis

    return as_axis(axis, "params.axis")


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
