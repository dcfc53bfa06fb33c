"""Turn request bodies (columnar JSON or npz) into validated numpy arrays, rejecting bad input."""

import dataclasses
import io
import zipfile
from dataclasses import dataclass, field

import numpy as np
from pydantic import ValidationError

from .errors import InvalidInput, UnsupportedMediaType
from .schemas import QFunctionIn, TrajectoriesIn

NPZ_MEDIA_TYPE = "application/x-npz"
JSON_MEDIA_TYPE = "application/json"
NPZ_EXPANSION_LIMIT = 16  # an npz may unpack to at most this many times the body limit


@dataclass(frozen=True)
class Limits:
    max_rows: int
    max_key_length: int
    max_body_bytes: int


@dataclass(frozen=True)
class QFunctionRows:
    keys: np.ndarray  # distinct keys, sorted
    obs_index: np.ndarray  # row -> key
    q: np.ndarray  # S x A float64
    weight: float
    label: str
    tags: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class TrajectorySteps:
    keys: np.ndarray
    trajectory_id: np.ndarray
    obs_index: np.ndarray
    action: np.ndarray  # -1 where the step has no action
    n_trajectories: int
    mode: str
    weight: float
    label: str
    tags: dict[str, str] = field(default_factory=dict)


def media_type(content_type: str | None) -> str:
    return (content_type or JSON_MEDIA_TYPE).split(";", 1)[0].strip().lower()


def parse_json(model: type[QFunctionIn] | type[TrajectoriesIn], body: bytes):
    """Validate a JSON body against its strict model; every failure is a 422 with the details."""
    try:
        return model.model_validate_json(body)
    except ValidationError as exc:
        raise InvalidInput(
            "the request body does not match the schema",
            details=exc.errors(include_url=False, include_context=False, include_input=False),
        ) from None


NUL_MESSAGE = "observation keys must not contain NUL characters"


def reject_nul(keys: list[str]) -> None:
    """Before numpy: it drops trailing NULs (so "a\\0" would count as "a"), PostgreSQL refuses them."""
    if "\x00" in "".join(keys):
        raise InvalidInput(NUL_MESSAGE)


def _check_keys(keys: np.ndarray, limits: Limits) -> None:
    lengths = np.char.str_len(keys) if keys.size else np.array([0])
    if keys.size and (lengths.min() == 0 or lengths.max() > limits.max_key_length):
        raise InvalidInput(
            f"observation keys must be 1..{limits.max_key_length} characters long",
            details={"max_key_length": limits.max_key_length},
        )


def _check_weight(weight: float) -> float:
    if not np.isfinite(weight) or weight <= 0:
        raise InvalidInput("weight must be a finite number > 0", details={"weight": weight})
    return float(weight)


def _dictionary(keys: np.ndarray, obs_index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Make keys distinct and sorted, remapping the row index: sorting K keys, not S rows."""
    if obs_index.size and (obs_index.min() < 0 or obs_index.max() >= keys.shape[0]):
        raise InvalidInput("obs_index must index into keys", details={"n_keys": int(keys.shape[0])})
    distinct, remap = np.unique(keys, return_inverse=True)
    return distinct, remap[obs_index]


def q_function_rows(
    keys: np.ndarray,
    obs_index: np.ndarray,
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
    if obs_index.shape != (q.shape[0],):
        raise InvalidInput(
            "there must be one observation per q row",
            details={"observations": int(obs_index.shape[0]), "rows": int(q.shape[0])},
        )
    if not np.isfinite(q).all():
        raise InvalidInput("q must hold finite numbers (no NaN or infinity)")
    _check_keys(keys, limits)
    distinct, index = _dictionary(keys, obs_index)
    return QFunctionRows(distinct, index, q, _check_weight(weight), label)


def _ragged_q(q: list[list[float]]) -> np.ndarray:
    lengths = {len(row) for row in q}
    if len(lengths) > 1:
        raise InvalidInput("every q row must have the same length", details={"lengths": sorted(lengths)})
    return np.asarray(q, dtype=np.float64).reshape(len(q), lengths.pop() if lengths else 0)


def q_function_from_json(body: bytes, n_actions: int, limits: Limits) -> QFunctionRows:
    payload = parse_json(QFunctionIn, body)
    q = _ragged_q(payload.q)
    reject_nul(payload.observations or payload.keys or [])
    if payload.observations is not None and payload.keys is None and payload.obs_index is None:
        keys = np.asarray(payload.observations, dtype=str)
        obs_index = np.arange(keys.shape[0])
    elif payload.observations is None and payload.keys is not None and payload.obs_index is not None:
        keys = np.asarray(payload.keys, dtype=str)
        obs_index = np.asarray(payload.obs_index, dtype=np.int64)
    else:
        raise InvalidInput("give either `observations`, or `keys` with `obs_index`")
    rows = q_function_rows(keys, obs_index, q, payload.weight, payload.label, n_actions, limits)
    return dataclasses.replace(rows, tags=payload.tags)


def _load_npz(body: bytes, limits: Limits) -> dict[str, np.ndarray]:
    """Read an npz without pickle, refusing archives that would unpack to far more than sent."""
    try:
        with zipfile.ZipFile(io.BytesIO(body)) as archive:
            unpacked = sum(info.file_size for info in archive.infolist())
        if unpacked > NPZ_EXPANSION_LIMIT * limits.max_body_bytes:
            raise InvalidInput("the npz body unpacks to more than the server accepts")
        with np.load(io.BytesIO(body), allow_pickle=False) as data:
            return {name: data[name] for name in data.files}
    except InvalidInput:
        raise
    except Exception as exc:  # zipfile, numpy and pickle refusals all mean a malformed body
        raise InvalidInput("the body is not a readable npz archive", details=str(exc)) from None


def _string_array(values: np.ndarray, name: str) -> np.ndarray:
    if values.dtype.kind not in "SU" or values.ndim != 1:
        raise InvalidInput(
            f"`{name}` must be a 1-D array of strings",
            details={"dtype": str(values.dtype), "shape": list(values.shape)},
        )
    if values.dtype.kind == "S":
        if values.size and (values.view(np.uint8) < 128).all():
            values = values.astype(np.str_)  # ASCII: a C cast, 5x faster than decoding each key
        else:
            try:
                values = np.char.decode(values, "utf-8")
            except UnicodeDecodeError:
                raise InvalidInput(f"`{name}` must be UTF-8 strings") from None
    if values.size:  # a NUL inside a key (numpy has already dropped trailing ones)
        code_points = values.view(np.uint32).reshape(values.shape[0], -1)
        if (np.count_nonzero(code_points, axis=1) != np.char.str_len(values)).any():
            raise InvalidInput(NUL_MESSAGE)
    return values


def q_function_from_npz(
    body: bytes, weight: float, label: str, n_actions: int, limits: Limits
) -> QFunctionRows:
    """Arrays `obs` + `q`, or dictionary-encoded `keys` + `obs_index` + `q`."""
    arrays = _load_npz(body, limits)
    if "q" not in arrays or arrays["q"].dtype.kind not in "fiu":
        raise InvalidInput("the npz must hold a numeric array `q`")
    q = arrays["q"].astype(np.float64, copy=False)
    if set(arrays) == {"obs", "q"}:
        keys = _string_array(arrays["obs"], "obs")
        obs_index = np.arange(keys.shape[0])
    elif set(arrays) == {"keys", "obs_index", "q"}:
        keys = _string_array(arrays["keys"], "keys")
        obs_index = arrays["obs_index"]
        if obs_index.dtype.kind not in "iu" or obs_index.ndim != 1:
            raise InvalidInput("`obs_index` must be a 1-D integer array")
    else:
        raise InvalidInput(
            "the npz must hold exactly `obs` and `q`, or `keys`, `obs_index` and `q`",
            details={"arrays": sorted(arrays)},
        )
    return q_function_rows(keys, obs_index, q, weight, label, n_actions, limits)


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


def trajectories_from_json(body: bytes, action_names: list[str], limits: Limits) -> TrajectorySteps:
    payload = parse_json(TrajectoriesIn, body)
    if not payload.trajectories or any(not t for t in payload.trajectories):
        raise InvalidInput("submit at least one trajectory, each with at least one step")
    n_steps = sum(len(t) for t in payload.trajectories)
    if n_steps > limits.max_rows:
        raise InvalidInput(f"at most {limits.max_rows} steps per submission", details={"steps": n_steps})
    actions = {name: index for index, name in enumerate(action_names)}
    obs: list[str] = []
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
            obs.append(step.obs)
            trajectory_id.append(t)
    reject_nul(obs)
    keys = np.asarray(obs, dtype=str)
    _check_keys(keys, limits)
    distinct, obs_index = np.unique(keys, return_inverse=True)
    return TrajectorySteps(
        keys=distinct,
        trajectory_id=np.asarray(trajectory_id, dtype=np.int64),
        obs_index=obs_index,
        action=np.asarray(action, dtype=np.int64),
        n_trajectories=len(payload.trajectories),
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
