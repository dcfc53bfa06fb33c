"""Which observation keys the store can keep: 1..max_key_length characters of text both
databases store (no NUL, no lone surrogate). One rule for contributions, queries and imports."""

import numpy as np

from ..errors import InvalidInput
from .key_arrays import key_lengths

NUL_MESSAGE = "observation keys must not contain NUL characters"


UNICODE_MESSAGE = "observation keys must be valid Unicode (no lone surrogates, nothing past U+10FFFF)"


MAX_CODE_POINT = 0x10FFFF


SURROGATES = (0xD800, 0xDFFF)


def reject_unstorable(keys: list[str]) -> None:
    """Before numpy and the database: numpy drops trailing NULs (so "a\\0" would count as
    "a"), PostgreSQL refuses NULs, and neither database can store a lone surrogate."""
    text = "".join(keys)
    if "\x00" in text:
        raise InvalidInput(NUL_MESSAGE)
    if not text.isascii():
        try:
            text.encode("utf-8")
        except UnicodeEncodeError:
            raise InvalidInput(UNICODE_MESSAGE) from None


def length_problem(shortest: int, longest: int, max_key_length: int) -> str | None:
    """The one rule for observation key lengths, for contributions, queries and imports alike."""
    if shortest == 0 or longest > max_key_length:
        return f"observation keys must be 1..{max_key_length} characters long"
    return None


def key_length_problem(keys: np.ndarray, max_key_length: int) -> str | None:
    if not keys.size:
        return None
    lengths = key_lengths(keys)
    return length_problem(int(lengths.min()), int(lengths.max()), max_key_length)


def invalid_code_points(code_points: np.ndarray) -> bool:
    surrogate = (code_points >= SURROGATES[0]) & (code_points <= SURROGATES[1])
    return bool((surrogate | (code_points > MAX_CODE_POINT)).any())


def text_problem(values: np.ndarray) -> str | None:
    """Why a 1-D str array holds text the databases cannot store, or None."""
    if values.dtype.kind == "O":  # keys stored back to back: decoded strictly from UTF-8
        return NUL_MESSAGE if "\x00" in "".join(values.tolist()) else None
    code_points = values.view(np.uint32).reshape(values.shape[0], -1)
    if code_points.max(initial=0) >= SURROGATES[0] and invalid_code_points(code_points):
        return UNICODE_MESSAGE
    # a NUL inside a key (numpy has already dropped trailing ones)
    if (np.count_nonzero(code_points, axis=1) != np.char.str_len(values)).any():
        return NUL_MESSAGE
    return None


def unstorable_keys(values: np.ndarray, max_key_length: int) -> str | None:
    """Why a 1-D str array is not a set of observation keys the store could have written."""
    if not values.size:
        return None
    return key_length_problem(values, max_key_length) or text_problem(values)
