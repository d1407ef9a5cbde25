"""Export bags to CSV / ``.npz`` / MATLAB ``.mat``; import legacy trial logs (CSV or ``.mat``) into bags.

Export (:func:`export_bag`): one table per topic, one row per message. Columns: ``timestamp_ns``
(bag time, int), ``t`` (s since the bag's first message), then the message fields flattened with
dotted names (``header.stamp`` in s since the epoch, ``header.frame_id``, ``position[0]``, ...;
strings arrays joined with ``;``, arrays of messages as JSON). CSV: ``<out>/<topic>.csv`` (topic
``/walker/encoders`` -> ``walker_encoders.csv``) plus ``trial_metadata.json``. ``.npz``: arrays
``<topic>.<field>`` (indexed fields stacked into an N x k array). ``.mat`` (``scipy.io.savemat``):
one struct per topic (``walker_encoders.t``, ``.position`` N x 2, ...) plus ``trial_metadata`` (JSON
text) -- what the old MATLAB tools of the HM2L rig can load.

Import (:func:`import_legacy`): a legacy trial log with named columns -> a bag with
``walker/encoders``, ``walker/accelerometer``, ``walker/inclinometer`` and the trial metadata. Columns
are recognised by name (case-insensitive; see :data:`COLUMN_NAMES`: ``t``/``time``, ``theta1``/
``encoder1``, ``ax``/``accel_x``, ``inclination``, ...; a ``_deg`` suffix means degrees, ``_g`` g,
``_ms``/``_us``/``_ns`` for time) or mapped explicitly (``{"Hip angle": "encoder1:deg"}``).
MAT files: equal-length vectors as variables, a struct of them, or a matrix plus a cell array of
column names (``data`` + ``names``/``columns``/``header``/``labels``).
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from walker_ros import contract as C

from .metadata import TrialMetadata, now_iso, software_info
from .progress import Progress
from .reader import BagError, BagReader, open_bag

if TYPE_CHECKING:
    from _csv import Writer as CsvWriter  # what csv.writer() returns

FORMATS = ("csv", "npz", "mat")
STANDARD_GRAVITY = 9.80665


# --- flattening ------------------------------------------------------------------------------------
def _is_time(v: Any) -> bool:
    return getattr(type(v), "__msgtype__", "") in ("builtin_interfaces/msg/Time", "builtin_interfaces/msg/Duration")


def flatten(msg: Any, prefix: str = "", out: dict[str, Any] | None = None) -> dict[str, Any]:
    """Flat {column: scalar} of a rosbags message object (see the module docstring)."""
    out = {} if out is None else out
    for name in getattr(msg, "__dataclass_fields__", {}):
        if name.startswith("_"):
            continue
        v = getattr(msg, name)
        key = prefix + name
        if _is_time(v):
            out[key] = v.sec + v.nanosec * 1e-9
        elif hasattr(v, "__dataclass_fields__"):
            flatten(v, key + ".", out)
        elif isinstance(v, np.ndarray):
            if v.ndim == 1 and v.dtype.kind in "biuf":
                for i, x in enumerate(v.tolist()):
                    out[f"{key}[{i}]"] = x
            else:
                out[key] = json.dumps(v.tolist())
        elif isinstance(v, (list, tuple)):
            if all(isinstance(x, str) for x in v):
                out[key] = ";".join(v)
            elif all(isinstance(x, (int, float, bool)) for x in v):
                for i, x in enumerate(v):
                    out[f"{key}[{i}]"] = x
            else:
                out[key] = json.dumps([_to_jsonable(x) for x in v])
        elif isinstance(v, (bool, int, float, str)):
            out[key] = v
        else:
            out[key] = str(v)
    return out


def _to_jsonable(v: Any) -> Any:
    if _is_time(v):
        return v.sec + v.nanosec * 1e-9
    if hasattr(v, "__dataclass_fields__"):
        return {k: _to_jsonable(getattr(v, k)) for k in v.__dataclass_fields__ if not k.startswith("_")}
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (list, tuple)):
        return [_to_jsonable(x) for x in v]
    return v


def topic_file_name(topic: str) -> str:
    name = re.sub(r"[^A-Za-z0-9_]+", "_", topic.strip("/"))
    return name or "root"


def matlab_name(name: str) -> str:
    """A valid MATLAB identifier (letters, digits, _; starts with a letter; <= 63 chars)."""
    n = re.sub(r"[^A-Za-z0-9_]+", "_", name).strip("_")
    if not n or not n[0].isalpha():
        n = "x_" + n
    return n[:63]


# --- export ---------------------------------------------------------------------------------------
class _Table:
    """Columns of one topic, growing; numeric columns become float/int arrays, the rest object arrays."""

    def __init__(self) -> None:
        self.columns: dict[str, list[Any]] = {}
        self.n = 0

    def add(self, row: Mapping[str, Any]) -> None:
        for k, v in row.items():
            col = self.columns.get(k)
            if col is None:
                col = self.columns[k] = [None] * self.n
            col.append(v)
        self.n += 1
        for col in self.columns.values():
            if len(col) < self.n:
                col.append(None)

    def arrays(self) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        groups: dict[str, list[tuple[int, str]]] = {}
        for k in self.columns:
            m = re.fullmatch(r"(.*)\[(\d+)\]", k)
            if m:
                groups.setdefault(m[1], []).append((int(m[2]), k))
            else:
                out[k] = self._array(self.columns[k])
        for base, items in groups.items():
            items.sort()
            cols = [self._array(self.columns[k], numeric=True) for _, k in items]
            out[base] = np.column_stack(cols) if cols else np.zeros((self.n, 0))
        return out

    @staticmethod
    def _array(values: list[Any], numeric: bool = False) -> np.ndarray:
        present = [v for v in values if v is not None]
        if all(isinstance(v, bool) for v in present) and present and not numeric:
            return np.array([bool(v) if v is not None else False for v in values])
        if all(isinstance(v, int) and not isinstance(v, bool) for v in present) and present and None not in values:
            return np.array(values, dtype=np.int64)
        if all(isinstance(v, (int, float)) for v in present):
            return np.array([math.nan if v is None else float(v) for v in values], dtype=np.float64)
        return np.array(["" if v is None else str(v) for v in values], dtype=object)


def export_bag(
    bag: Path | str | BagReader,
    out: Path | str,
    fmt: str = "csv",
    topics: Iterable[str] | None = None,
    progress: bool | None = None,
) -> list[Path]:
    """Export ``topics`` (None = all decodable ones) of a bag. Returns the files written."""
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    reader = bag if isinstance(bag, BagReader) else open_bag(bag)
    try:
        chosen = reader._select(topics)
        undecodable = [t for t in chosen if reader.topics[t].msgtype not in reader.typestore.fielddefs]
        if undecodable and topics is not None:
            raise BagError(
                reader.path,
                f"cannot export {', '.join(undecodable)}: unknown message type(s) "
                f"{', '.join(sorted({reader.topics[t].msgtype for t in undecodable}))}",
            )
        chosen = [t for t in chosen if t not in undecodable]
        out = Path(out)
        t0 = reader.start_ns
        total = sum(reader.topics[t].count for t in chosen)
        meta = reader.trial_metadata()
        bar = Progress(f"export {fmt}", total, enabled=progress, force=bool(progress))
        written: list[Path] = []
        if fmt == "csv":
            written = _export_csv(reader, chosen, out, t0, bar, meta)
        else:
            tables: dict[str, _Table] = {t: _Table() for t in chosen}
            for m, msg in reader.decoded(chosen):
                row = {"timestamp_ns": m.timestamp, "t": (m.timestamp - t0) * 1e-9}
                flatten(msg, "", row)
                tables[m.topic].add(row)
                bar.advance()
            arrays = {t: tab.arrays() for t, tab in tables.items()}
            meta_json = meta.to_json() if meta else ""
            if out.suffix != f".{fmt}":
                out = out.with_suffix(f".{fmt}") if out.suffix in (".npz", ".mat", "") else Path(f"{out}.{fmt}")
            out.parent.mkdir(parents=True, exist_ok=True)
            if fmt == "npz":
                flat = {
                    f"{topic_file_name(t)}.{k}": (v.astype(str) if v.dtype == object else v)
                    for t, cols in arrays.items()
                    for k, v in cols.items()
                }
                flat["trial_metadata"] = np.array(meta_json)
                np.savez_compressed(out, **flat)  # type: ignore[arg-type]  # array names; none is allow_pickle
            else:
                from scipy.io import savemat

                mdict: dict[str, Any] = {}
                for t, cols in arrays.items():
                    struct: dict[str, Any] = {}
                    for k, v in cols.items():
                        name = matlab_name(k.replace(".", "_"))
                        struct[name] = (
                            v.reshape(-1, 1)
                            if v.ndim == 1 and v.dtype != object
                            else (np.array(v, dtype=object).reshape(-1, 1) if v.dtype == object else v)
                        )
                    mdict[matlab_name(topic_file_name(t))] = struct
                mdict["trial_metadata"] = meta_json
                mdict["bag_start_ns"] = np.int64(t0)
                savemat(str(out), mdict, long_field_names=True, do_compression=True, oned_as="column")
            written = [out]
        bar.close()
        return written
    finally:
        if not isinstance(bag, BagReader):
            reader.close()


def _export_csv(
    reader: BagReader, chosen: list[str], out: Path, t0: int, bar: Progress, meta: TrialMetadata | None
) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, Any] = {}
    writers: dict[str, tuple[CsvWriter, list[str]]] = {}
    extra_warned: set[str] = set()
    written: list[Path] = []
    try:
        for m, msg in reader.decoded(chosen):
            row = {"timestamp_ns": m.timestamp, "t": f"{(m.timestamp - t0) * 1e-9:.9f}"}
            flatten(msg, "", row)
            if m.topic not in writers:
                path = out / f"{topic_file_name(m.topic)}.csv"
                f = files[m.topic] = open(path, "w", newline="", encoding="utf-8")
                w = csv.writer(f)
                header = list(row)
                w.writerow(header)
                writers[m.topic] = (w, header)
                written.append(path)
            w, header = writers[m.topic]
            if len(row) != len(header) and m.topic not in extra_warned and set(row) - set(header):
                extra_warned.add(m.topic)
                reader.warnings.append(
                    f"{m.topic}: messages with more fields than the first one (variable-length "
                    f"arrays): the extra columns are dropped in the CSV; use npz or mat"
                )
            w.writerow([_csv_value(row.get(k)) for k in header])
            bar.advance()
    finally:
        for f in files.values():
            f.close()
    meta_path = out / "trial_metadata.json"
    meta_path.write_text(json.dumps(meta.to_dict() if meta else None, indent=2, sort_keys=True), encoding="utf-8")
    written.append(meta_path)
    return written


def _csv_value(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, bool):
        return int(v)
    return v


# --- import ---------------------------------------------------------------------------------------
#: target -> recognised column names (lower case, spaces/dashes as '_'); unit suffixes are handled separately
COLUMN_NAMES: dict[str, list[str]] = {
    "time": ["t", "time", "timestamp", "seconds", "sec", "time_s", "t_s"],
    "encoder1": ["theta1", "theta_1", "encoder1", "encoder_1", "enc1", "enc_1", "leg1", "leg_1", "q1", "angle1"],
    "encoder2": ["theta2", "theta_2", "encoder2", "encoder_2", "enc2", "enc_2", "leg2", "leg_2", "q2", "angle2"],
    "accel_x": ["ax", "a_x", "accel_x", "acc_x", "accx", "acceleration_x"],
    "accel_y": ["ay", "a_y", "accel_y", "acc_y", "accy", "acceleration_y"],
    "accel_z": ["az", "a_z", "accel_z", "acc_z", "accz", "acceleration_z"],
    "inclination": ["inclination", "inclinometer", "incl", "tilt", "inclination_angle"],
}
UNIT_SUFFIXES = {
    "deg": math.pi / 180.0,
    "rad": 1.0,
    "g": STANDARD_GRAVITY,
    "mps2": 1.0,
    "ms": 1e-3,
    "us": 1e-6,
    "ns": 1e-9,
    "s": 1.0,
}


def _norm(name: str) -> str:
    return re.sub(r"[\s\-./()]+", "_", name.strip().lower()).strip("_")


def map_columns(names: Iterable[str], explicit: Mapping[str, str] | None = None) -> dict[str, tuple[str, float]]:
    """target -> (column, scale to SI) for the recognised columns."""
    names = list(names)
    mapping: dict[str, tuple[str, float]] = {}
    for column, spec in (explicit or {}).items():
        target, _, unit = spec.partition(":")
        if target not in COLUMN_NAMES:
            raise ValueError(f"unknown import target {target!r} (known: {', '.join(COLUMN_NAMES)})")
        if column not in names:
            raise ValueError(f"column {column!r} not in the file (columns: {', '.join(names)})")
        mapping[target] = (column, UNIT_SUFFIXES[unit] if unit else 1.0)
    for column in names:
        n = _norm(column)
        for target, candidates in COLUMN_NAMES.items():
            if target in mapping:
                continue
            scale = 1.0
            base = n
            if n not in candidates:
                head, _, suffix = n.rpartition("_")
                if suffix in UNIT_SUFFIXES and head in candidates:
                    base, scale = head, UNIT_SUFFIXES[suffix]
                else:
                    continue
            if target == "time" and base == n and n.endswith(("_s",)):
                scale = 1.0
            mapping[target] = (column, scale)
            break
    return mapping


def read_legacy(path: Path | str) -> dict[str, np.ndarray]:
    """Named columns of a legacy log (CSV/TXT or MAT) as float arrays of equal length."""
    path = Path(path)
    if not path.is_file():
        raise BagError(path, "does not exist" if not path.exists() else "is not a file")
    if path.suffix.lower() == ".mat":
        return _read_mat(path)
    return _read_csv(path)


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    text = path.read_text(encoding="utf-8-sig", errors="replace")
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith(("#", "%"))]
    if not lines:
        raise BagError(path, "empty file (no columns)")
    try:
        dialect = csv.Sniffer().sniff(lines[0] + "\n" + "\n".join(lines[1:5]), delimiters=",;\t ")
        delim = dialect.delimiter
    except csv.Error:
        delim = ","
    rows = list(csv.reader(io.StringIO("\n".join(lines)), delimiter=delim, skipinitialspace=True))
    header = [h.strip() for h in rows[0]]
    if all(_is_number(h) for h in header if h):
        raise BagError(path, "no header row with column names (the first line holds numbers)")
    columns: dict[str, list[float]] = {h: [] for h in header}
    for i, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise BagError(path, f"line {i}: {len(row)} values, but {len(header)} column names")
        for h, v in zip(header, row):
            v = v.strip()
            try:
                columns[h].append(float(v) if v else math.nan)
            except ValueError:
                raise BagError(path, f"line {i}, column {h!r}: not a number: {v!r}") from None
    return {h: np.asarray(v, dtype=np.float64) for h, v in columns.items() if h}


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _read_mat(path: Path) -> dict[str, np.ndarray]:
    from scipy.io import loadmat

    try:
        data = loadmat(str(path), squeeze_me=True, struct_as_record=False)
    except NotImplementedError:
        raise BagError(
            path, "MATLAB v7.3 (HDF5) files are not supported: save with -v7 in MATLAB, or export CSV"
        ) from None
    except Exception as exc:  # noqa: BLE001 - scipy raises ValueError/TypeError/... for non-MAT input
        raise BagError(path, f"not a readable MATLAB .mat file ({exc})") from None
    variables = {k: v for k, v in data.items() if not k.startswith("__")}
    # a matrix + a list of names
    names_var = next(
        (variables[k] for k in ("names", "columns", "header", "labels", "colnames") if k in variables), None
    )
    matrix_var = next((variables[k] for k in ("data", "log", "values", "matrix") if k in variables), None)
    if names_var is not None and matrix_var is not None and np.ndim(matrix_var) == 2:
        names = [str(n).strip() for n in np.atleast_1d(names_var)]
        m = np.asarray(matrix_var, dtype=np.float64)
        if m.shape[1] != len(names) and m.shape[0] == len(names):
            m = m.T
        if m.shape[1] != len(names):
            raise BagError(path, f"{m.shape[1]} data columns but {len(names)} names")
        return {n: m[:, i] for i, n in enumerate(names)}
    # a struct of vectors
    structs = [v for v in variables.values() if hasattr(v, "_fieldnames")]
    if len(structs) == 1 and not any(_vector(v) is not None for v in variables.values()):
        variables = {f: getattr(structs[0], f) for f in structs[0]._fieldnames}
    columns = {k: vec for k, v in variables.items() if (vec := _vector(v)) is not None}
    if not columns:
        raise BagError(path, "no named numeric columns (expected vectors, a struct of vectors, or data + names)")
    lengths = {len(v) for v in columns.values()}
    if len(lengths) > 1:
        longest = max(lengths)
        columns = {k: v for k, v in columns.items() if len(v) == longest}
    return columns


def _vector(v: Any) -> np.ndarray | None:
    if isinstance(v, np.ndarray) and v.dtype.kind in "biuf" and v.ndim == 1 and v.size > 1:
        return v.astype(np.float64)
    return None


def import_legacy(
    source: Path | str,
    out: Path | str,
    *,
    column_map: Mapping[str, str] | None = None,
    start_time: float | str = 0.0,
    storage: str = "mcap",
    trial_label: str = "",
    params: str = "",
    operator_notes: str = "",
    progress: bool | None = None,
) -> dict[str, Any]:
    """Convert a legacy trial log into a bag at ``out``. Returns a summary (rows, topics, mapping, ignored columns).

    ``start_time``: epoch seconds of the log's t = 0 (bag timestamps = start_time + t).
    """
    from .writer import BagWriter

    source = Path(source)
    cols = read_legacy(source)
    try:
        mapping = map_columns(cols, column_map)
    except ValueError as exc:
        raise BagError(source, str(exc)) from None
    if "time" not in mapping:
        raise BagError(
            source,
            f"no time column (looked for {', '.join(COLUMN_NAMES['time'])}; "
            f"columns: {', '.join(cols)}); map one with --map NAME=time",
        )
    sensors = [t for t in mapping if t != "time"]
    if not sensors:
        raise BagError(source, f"no sensor columns recognised (columns: {', '.join(cols)}); map them with --map")
    tcol, tscale = mapping["time"]
    t = cols[tcol] * tscale
    if np.isnan(t).any():
        raise BagError(source, f"time column {tcol!r}: missing value in row {int(np.flatnonzero(np.isnan(t))[0]) + 1}")
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = int(bad[0])
        raise BagError(
            source,
            f"timestamps out of order: time column {tcol!r} does not increase at data row {i + 2} "
            f"({t[i + 1]!r} s after {t[i]!r} s)",
        )
    from decimal import Decimal

    start_ns = int(Decimal(str(start_time)) * 10**9)  # exact: float64 has ~256 ns resolution at 1.6e18 ns
    stamps = start_ns + np.round(t * 1e9).astype(np.int64)
    value = {k: cols[c] * s for k, (c, s) in mapping.items() if k != "time"}
    used = {c for c, _ in mapping.values()}
    ignored = [c for c in cols if c not in used]

    meta = TrialMetadata(
        trial_label=trial_label,
        source="import",
        operator_notes=operator_notes,
        software=software_info(),
        imported_from=str(source.resolve()),
        extra={
            "import": {
                "columns": {k: c for k, (c, _) in mapping.items()},
                "ignored_columns": ignored,
                "imported": now_iso(),
                "start_time": start_time,
            }
        },
    )
    if params:
        meta.set_params(params)
        if trial_label:
            meta.trial_label = trial_label
    from .typestore import walker_typestore

    store = walker_typestore()
    T = store.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    writer = BagWriter(out, storage=storage, typestore=store, custom_data={"walker_trial": meta.to_json()})
    n = len(t)
    enc, acc, inc, meta_topic = (C.ENCODERS, C.ACCELEROMETER, C.INCLINOMETER, C.TRIAL_METADATA)
    counts = {enc.bag_name: 0, acc.bag_name: 0, inc.bag_name: 0}
    has_enc = "encoder1" in value or "encoder2" in value
    has_acc = any(k.startswith("accel_") for k in value)
    has_incl = "inclination" in value
    try:
        writer.add_topic(meta_topic.bag_name, meta_topic.msgtype, qos=meta_topic.qos)
        writer.write(
            meta_topic.bag_name,
            int(stamps[0]),
            bytes(store.serialize_cdr(T[meta_topic.msgtype](data=meta.to_json()), meta_topic.msgtype)),
        )
        for topic, present in ((enc, has_enc), (acc, has_acc), (inc, has_incl)):
            if present:
                writer.add_topic(topic.bag_name, topic.msgtype, qos=topic.qos)
        nan2 = np.full(n, math.nan)
        e1, e2 = value.get("encoder1", nan2), value.get("encoder2", nan2)
        ax, ay, az = (value.get(k, nan2) for k in ("accel_x", "accel_y", "accel_z"))
        incl = value.get("inclination", nan2)
        empty = np.zeros(0)
        Vec3, Quat = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
        not_measured = np.array([-1.0] + [0.0] * 8)
        zeros9 = np.zeros(9)
        with Progress("import", n, enabled=progress, force=bool(progress)) as bar:
            for i in range(n):
                st = int(stamps[i])
                stamp = Time(sec=st // 1_000_000_000, nanosec=st % 1_000_000_000)
                if has_enc and not (math.isnan(e1[i]) and math.isnan(e2[i])):
                    msg = T[enc.msgtype](
                        header=Header(stamp=stamp, frame_id=enc.frame_id),
                        name=["leg1", "leg2"],
                        position=np.array([e1[i], e2[i]]),
                        velocity=empty,
                        effort=empty,
                    )
                    writer.write(enc.bag_name, st, bytes(store.serialize_cdr(msg, enc.msgtype)))
                    counts[enc.bag_name] += 1
                if has_acc and not (math.isnan(ax[i]) and math.isnan(ay[i]) and math.isnan(az[i])):
                    msg = T[acc.msgtype](
                        header=Header(stamp=stamp, frame_id=acc.frame_id),
                        orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0),
                        orientation_covariance=not_measured,
                        angular_velocity=Vec3(x=0.0, y=0.0, z=0.0),
                        angular_velocity_covariance=not_measured,
                        linear_acceleration=Vec3(x=float(ax[i]), y=float(ay[i]), z=float(az[i])),
                        linear_acceleration_covariance=zeros9,
                    )
                    writer.write(acc.bag_name, st, bytes(store.serialize_cdr(msg, acc.msgtype)))
                    counts[acc.bag_name] += 1
                if has_incl and not math.isnan(incl[i]):
                    msg = T[inc.msgtype](
                        header=Header(stamp=stamp, frame_id=inc.frame_id), angle=float(incl[i]), angle_variance=0.0
                    )
                    writer.write(inc.bag_name, st, bytes(store.serialize_cdr(msg, inc.msgtype)))
                    counts[inc.bag_name] += 1
                if i % 1000 == 0:
                    bar.update(i)
            bar.update(n)
        writer.close()
    except BaseException:
        writer.abort()
        import shutil

        shutil.rmtree(out, ignore_errors=True)  # a half-imported bag is of no use
        raise
    return {
        "rows": n,
        "topics": {k: v for k, v in counts.items() if v},
        "columns": {k: c for k, (c, _) in mapping.items()},
        "ignored_columns": ignored,
        "out": str(out),
    }
