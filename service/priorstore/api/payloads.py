"""Turn request bodies (columnar JSON or npz) into validated numpy arrays, rejecting bad input."""

import dataclasses
import io
import re
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
import orjson
from pydantic import BaseModel, TypeAdapter, ValidationError

from ..errors import InvalidInput, PayloadTooLarge, UnsupportedMediaType
from ..settings import Limits
from ..store.key_arrays import key_array
from ..store.key_text import key_length_problem, length_problem, reject_unstorable, text_problem
from .schemas import QFunctionIn, Step, TrajectoriesIn

Model = TypeVar("Model", bound=BaseModel)
Parsed = TypeVar("Parsed")
NPZ_MEDIA_TYPE = "application/x-npz"
JSON_MEDIA_TYPE = "application/json"
NPZ_EXPANSION_LIMIT = 16  # an npz may unpack to at most this many times the body limit


@dataclass(frozen=True)
class QFunctionRows:
    keys: np.ndarray  # distinct keys, sorted
    key_index: np.ndarray  # row -> key
    q: np.ndarray  # S x A float64
    weight: float
    label: str
    tags: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class TrajectorySteps:
    keys: np.ndarray
    trajectory_id: np.ndarray
    key_index: np.ndarray
    action: np.ndarray  # -1 where the step has no action
    mode: str
    weight: float
    label: str
    tags: dict[str, str] = field(default_factory=dict)


def media_type(content_type: str | None) -> str:
    return (content_type or JSON_MEDIA_TYPE).split(";", 1)[0].strip().lower()


def parse_json(model: type[Model], body: bytes) -> Model:
    """Validate a JSON body against its strict model; every failure is a 422 with the details."""
    try:
        return model.model_validate_json(body)
    except ValidationError as exc:
        raise InvalidInput(
            "the request body does not match the schema",
            details=exc.errors(include_url=False, include_context=False, include_input=False),
        ) from None


_JSON_STRING = re.compile(rb'"[^"\\]*(?:\\.[^"\\]*)*"')


def check_json_values(body: bytes, limit: int) -> None:
    """Refuse, before it is parsed, a JSON body of more than about `limit` values: parsing
    makes an object of each, so 12 million one-digit ids cost half a GiB before a model
    could count them. Commas bound the values; only when they could be too many are the
    strings (and the commas inside them) left out to count again."""
    if body.count(b",") < limit or _JSON_STRING.sub(b'""', body).count(b",") < limit:
        return
    raise PayloadTooLarge(
        f"the body holds more than {limit} values, more than any valid request",
        details={"max_values": limit},
    )


def _check_keys(keys: np.ndarray, limits: Limits) -> None:
    problem = key_length_problem(keys, limits.max_key_length)
    if problem:
        raise InvalidInput(problem, details={"max_key_length": limits.max_key_length})


def check_query_keys(keys: list[str], limits: Limits) -> None:
    """The observation keys of a prior read: how many, how long, and storable text."""
    if len(keys) > limits.max_query_keys:
        raise InvalidInput(
            f"at most {limits.max_query_keys} observations per query", details={"got": len(keys)}
        )
    lengths = [len(key) for key in keys] or [1]
    problem = length_problem(min(lengths), max(lengths), limits.max_key_length)
    if problem:
        raise InvalidInput(problem)
    reject_unstorable(keys)


def _check_weight(weight: float) -> float:
    if not np.isfinite(weight) or weight <= 0:
        raise InvalidInput("weight must be a finite number > 0", details={"weight": weight})
    return float(weight)


def _dictionary(keys: np.ndarray, key_index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Make keys distinct and sorted, remapping the row index: sorting K keys, not S rows."""
    if key_index.size and (key_index.min() < 0 or key_index.max() >= keys.shape[0]):
        raise InvalidInput("obs_index must index into keys", details={"n_keys": int(keys.shape[0])})
    distinct, remap = np.unique(keys, return_inverse=True)
    return distinct, remap[key_index]


def q_function_rows(
    keys: np.ndarray,
    key_index: np.ndarray,
    q: np.ndarray,
    weight: float,
    label: str,
    n_actions: int,
    limits: Limits,
) -> QFunctionRows:
    """Check shapes and values shared by the JSON and npz forms."""
    if q.ndim != 2 or q.shape[0] == 0:
        raise InvalidInput("q must be a non-empty S x A matrix", details={"shape": list(q.shape)})
    if q.shape[1] != n_actions:
        raise InvalidInput(
            f"each q row must have {n_actions} values, one per action",
            details={"expected": n_actions, "got": int(q.shape[1])},
        )
    if q.shape[0] > limits.max_rows:
        raise InvalidInput(
            f"at most {limits.max_rows} rows per submission", details={"rows": int(q.shape[0])}
        )
    if key_index.shape != (q.shape[0],):
        raise InvalidInput(
            "there must be one observation per q row",
            details={"observations": int(key_index.shape[0]), "rows": int(q.shape[0])},
        )
    if not np.isfinite(q).all():
        raise InvalidInput("q must hold finite numbers (no NaN or infinity)")
    _check_keys(keys, limits)
    distinct, index = _dictionary(keys, key_index)
    return QFunctionRows(distinct, index, q, _check_weight(weight), label)


def _ragged_q(q: list[list[float]]) -> np.ndarray:
    lengths = {len(row) for row in q}
    if len(lengths) > 1:
        raise InvalidInput("every q row must have the same length", details={"lengths": sorted(lengths)})
    return np.asarray(q, dtype=np.float64).reshape(len(q), lengths.pop() if lengths else 0)


def q_function_from_json(body: bytes, n_actions: int, limits: Limits) -> QFunctionRows:
    payload = parse_json(QFunctionIn, body)
    q = _ragged_q(payload.q)
    reject_unstorable(payload.observations or payload.keys or [])
    if payload.observations is not None and payload.keys is None and payload.obs_index is None:
        keys = key_array(payload.observations)
        key_index = np.arange(keys.shape[0])
    elif payload.observations is None and payload.keys is not None and payload.obs_index is not None:
        keys = key_array(payload.keys)
        key_index = np.asarray(payload.obs_index, dtype=np.int64)
    else:
        raise InvalidInput("give either `observations`, or `keys` with `obs_index`")
    rows = q_function_rows(keys, key_index, q, payload.weight, payload.label, n_actions, limits)
    return dataclasses.replace(rows, tags=payload.tags)


@dataclass(frozen=True)
class NpzMember:
    """What an npz member's .npy header declares, read before any of its data."""

    shape: tuple[int, ...]
    dtype: np.dtype

    def converted_bytes(self) -> int:
        """Its size once converted: q to float64, byte strings to str (4 bytes a character)."""
        per_item = (
            8 if self.dtype.kind in "fiu" else self.dtype.itemsize * (4 if self.dtype.kind == "S" else 1)
        )
        return int(np.prod(self.shape, dtype=np.int64)) * per_item


NPY_HEADER_READERS = {
    (1, 0): np.lib.format.read_array_header_1_0,
    (2, 0): np.lib.format.read_array_header_2_0,
}


def _member_header(archive: zipfile.ZipFile, info: zipfile.ZipInfo) -> NpzMember:
    name = info.filename
    if not name.endswith(".npy"):
        raise InvalidInput("every npz member must be a .npy array", details={"member": name})
    with archive.open(info) as member:
        version = np.lib.format.read_magic(member)
        if version not in NPY_HEADER_READERS:
            raise InvalidInput(f"npz member {name} has an unsupported .npy version {version}")
        shape, _, dtype = NPY_HEADER_READERS[version](member)
    return NpzMember(tuple(shape), dtype)


def _check_members(headers: dict[str, NpzMember], n_actions: int, limits: Limits) -> None:
    """Shapes, dtypes and the converted size, all from the headers: nothing is unpacked yet."""
    layouts = ({"obs", "q"}, {"keys", "obs_index", "q"})
    if set(headers) not in layouts:
        raise InvalidInput(
            "the npz must hold exactly `obs` and `q`, or `keys`, `obs_index` and `q`",
            details={"arrays": sorted(headers)},
        )
    for name, header in headers.items():
        kinds, ndim = MEMBER_LAYOUT[name]
        if header.dtype.kind not in kinds or header.dtype.hasobject or len(header.shape) != ndim:
            raise InvalidInput(
                f"`{name}` must be a {ndim}-D array of {MEMBER_KIND_NAMES[kinds]}",
                details={"dtype": str(header.dtype), "shape": list(header.shape)},
            )
        if header.shape[0] > limits.max_rows:
            raise InvalidInput(
                f"at most {limits.max_rows} rows per submission",
                details={"array": name, "rows": header.shape[0]},
            )
    q = headers["q"]
    if q.shape[1] != n_actions:
        raise InvalidInput(
            f"each q row must have {n_actions} values, one per action",
            details={"expected": n_actions, "got": q.shape[1]},
        )
    if (
        sum(header.converted_bytes() for header in headers.values())
        > NPZ_EXPANSION_LIMIT * limits.max_body_bytes
    ):
        raise InvalidInput("the npz body unpacks to more than the server accepts")


MEMBER_LAYOUT = {"obs": ("SU", 1), "keys": ("SU", 1), "obs_index": ("iu", 1), "q": ("fiu", 2)}
MEMBER_KIND_NAMES = {"SU": "strings", "iu": "integers", "fiu": "numbers"}


def _load_npz(body: bytes, n_actions: int, limits: Limits) -> dict[str, np.ndarray]:
    """Read an npz without pickle, checking every member's header before unpacking any."""
    try:
        with zipfile.ZipFile(io.BytesIO(body)) as archive:
            infos = archive.infolist()
            headers = {info.filename.removesuffix(".npy"): _member_header(archive, info) for info in infos}
            _check_members(headers, n_actions, limits)
            arrays = {}
            for info in infos:
                with archive.open(info) as member:
                    arrays[info.filename.removesuffix(".npy")] = np.lib.format.read_array(
                        member, allow_pickle=False
                    )
            return arrays
    except InvalidInput:
        raise
    except Exception as exc:  # zipfile and numpy refusals all mean a malformed body
        raise InvalidInput("the body is not a readable npz archive", details=str(exc)) from None


def _string_array(values: np.ndarray, name: str) -> np.ndarray:
    """Keys of an npz member whose header said 1-D strings, as valid, NUL-free str."""
    if values.dtype.kind == "S":
        if values.size and (values.view(np.uint8) < 128).all():
            values = values.astype(np.str_)  # ASCII: a C cast, 5x faster than decoding each key
        else:
            try:
                values = np.char.decode(values, "utf-8")
            except UnicodeDecodeError:
                raise InvalidInput(f"`{name}` must be UTF-8 strings") from None
    problem = text_problem(values) if values.size else None
    if problem is not None:
        raise InvalidInput(problem)
    return values


def q_function_from_npz(
    body: bytes, weight: float, label: str, n_actions: int, limits: Limits
) -> QFunctionRows:
    """Arrays `obs` + `q`, or dictionary-encoded `keys` + `obs_index` + `q`."""
    arrays = _load_npz(body, n_actions, limits)
    q = arrays["q"].astype(np.float64, copy=False)
    if "obs" in arrays:
        keys = _string_array(arrays["obs"], "obs")
        key_index = np.arange(keys.shape[0])
    else:
        keys = _string_array(arrays["keys"], "keys")
        key_index = arrays["obs_index"]
    return q_function_rows(keys, key_index, q, weight, label, n_actions, limits)


def _action_index(action: int | str | None, actions: dict[str, int], where: dict[str, int]) -> int:
    if action is None:
        return -1
    if isinstance(action, str):
        if action not in actions:
            raise InvalidInput(f"unknown action {action!r}", details={**where, "actions": list(actions)})
        return actions[action]
    if not 0 <= action < len(actions):
        raise InvalidInput(f"action index {action} is out of range 0..{len(actions) - 1}", details=where)
    return action


SLICED_PARSE_BYTES = 1 << 20  # trajectory bodies past this are validated a slice at a time
STEPS_PER_SLICE = 20_000
_STEPS = TypeAdapter(list[Step])


def _validated(validate: Callable[[Any], Parsed], value: Any, loc: tuple[Any, ...]) -> Parsed:
    try:
        return validate(value)
    except ValidationError as exc:
        details = exc.errors(include_url=False, include_context=False, include_input=False)
        for error in details:  # a slice's positions, put back in the whole body
            where = list(error["loc"])
            if where and isinstance(where[0], int) and len(loc) == 3:
                where[0] += loc[2]
                error["loc"] = (*loc[:2], *where)
            else:
                error["loc"] = (*loc, *where)
        raise InvalidInput("the request body does not match the schema", details=details) from None


def _parse_trajectories(body: bytes) -> TrajectoriesIn:
    """pydantic validates a whole JSON body in one call that holds the GIL: for a million
    steps, seconds in which the event loop (in another thread) answers nothing. A big body is
    parsed by orjson instead and its steps validated a slice at a time, same rules, so the
    loop gets its turns between slices."""
    if len(body) <= SLICED_PARSE_BYTES:
        return parse_json(TrajectoriesIn, body)
    try:
        raw = orjson.loads(body)
    except orjson.JSONDecodeError as exc:
        raise InvalidInput("the request body is not valid JSON", details=str(exc)) from None
    trajectories = raw.get("trajectories") if isinstance(raw, dict) else None
    if not isinstance(trajectories, list) or not all(isinstance(t, list) for t in trajectories):
        return parse_json(TrajectoriesIn, body)  # the one-call path says exactly what is wrong
    header = _validated(TrajectoriesIn.model_validate, {**raw, "trajectories": []}, ())
    steps = [
        [
            step
            for start in range(0, len(trajectory), STEPS_PER_SLICE)
            for step in _validated(
                _STEPS.validate_python,
                trajectory[start : start + STEPS_PER_SLICE],
                ("trajectories", t, start),
            )
        ]
        for t, trajectory in enumerate(trajectories)
    ]
    return header.model_copy(update={"trajectories": steps})


def trajectories_from_json(body: bytes, action_names: list[str], limits: Limits) -> TrajectorySteps:
    payload = _parse_trajectories(body)
    if not payload.trajectories or any(not t for t in payload.trajectories):
        raise InvalidInput("submit at least one trajectory, each with at least one step")
    n_steps = sum(len(t) for t in payload.trajectories)
    if n_steps > limits.max_rows:
        raise InvalidInput(f"at most {limits.max_rows} steps per submission", details={"steps": n_steps})
    actions = {name: index for index, name in enumerate(action_names)}
    step_keys: list[str] = []
    trajectory_id: list[int] = []
    action: list[int] = []
    for t, trajectory in enumerate(payload.trajectories):
        last = len(trajectory) - 1
        for s, step in enumerate(trajectory):
            if step.action is None and s != last:
                raise InvalidInput(
                    "only the last step of a trajectory may have no action",
                    details={"trajectory": t, "step": s},
                )
            action.append(_action_index(step.action, actions, {"trajectory": t, "step": s}))
            step_keys.append(step.obs)
            trajectory_id.append(t)
    reject_unstorable(step_keys)
    keys = key_array(step_keys)
    _check_keys(keys, limits)
    distinct, key_index = np.unique(keys, return_inverse=True)
    return TrajectorySteps(
        keys=distinct,
        trajectory_id=np.asarray(trajectory_id, dtype=np.int64),
        key_index=key_index,
        action=np.asarray(action, dtype=np.int64),
        mode=payload.mode,
        weight=_check_weight(payload.weight),
        label=payload.label,
        tags=payload.tags,
    )


def require_media_type(content_type: str | None, allowed: tuple[str, ...]) -> str:
    kind = media_type(content_type)
    if kind not in allowed:
        raise UnsupportedMediaType(
            f"content type {kind!r} is not accepted here", details={"accepted": list(allowed)}
        )
    return kind
