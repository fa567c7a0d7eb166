"""Password hashing (argon2id), verification that does not reveal which users exist, and
generated passwords.

The hasher uses RFC 9106's second recommended profile (argon2-cffi's default, pinned here
so an upgrade of the library cannot silently change it): argon2id, time cost 3 passes,
memory cost 64 MiB, parallelism 4 lanes, 16-byte salt, 32-byte hash. One verification takes
~0.1–0.2 s on the clinic PC, which is what makes guessing expensive. Hashes carry their
parameters, so raising them later only needs :func:`needs_rehash` at the next login.

At 64 MiB a hash, concurrent logins could take the machine's memory (FastAPI runs sync
routes on up to 40 threads); :data:`MAX_CONCURRENT_HASHES` bounds it, the rest wait.
"""

from __future__ import annotations

import secrets
import threading
from functools import cache

import anyio.to_thread
from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError, VerifyMismatchError
from argon2.profiles import RFC_9106_LOW_MEMORY

MIN_PASSWORD_LENGTH = 10
"""Password policy for accounts created or reset (the login form accepts any length ≥ 1)."""
MAX_PASSWORD_LENGTH = 1024
"""Longer inputs are refused before hashing: they only cost time."""
MAX_CONCURRENT_HASHES = 4
"""Hashes computed at once (4 × 64 MiB); further callers wait for a slot."""

_HASHER = PasswordHasher.from_parameters(RFC_9106_LOW_MEMORY)
_SLOTS = threading.BoundedSemaphore(MAX_CONCURRENT_HASHES)

# Lower case without the look-alikes 0/o and 1/l: a generated password is read off a screen
# and typed once. 32 symbols, 20 of them: 5 bits × 20 = 100 bits.
_ALPHABET = "abcdefghijkmnpqrstuvwxyz23456789"
_GROUPS = 4
_GROUP_LEN = 5


def hash_password(password: str) -> str:
    """The argon2id hash (PHC string, ``$argon2id$v=19$m=65536,t=3,p=4$…``) of ``password``."""
    with _SLOTS:
        return _HASHER.hash(password)


def verify_password(password_hash: str, password: str) -> bool:
    """True when ``password`` matches ``password_hash``.

    The comparison is libargon2's constant-time one. A malformed or foreign hash is a
    mismatch, never an exception.
    """
    try:
        with _SLOTS:
            return _HASHER.verify(password_hash, password)
    except (VerifyMismatchError, VerificationError, InvalidHashError):
        return False


def needs_rehash(password_hash: str) -> bool:
    """True when the hash was made with other parameters than :data:`_HASHER`'s."""
    try:
        return _HASHER.check_needs_rehash(password_hash)
    except (InvalidHashError, ValueError):
        return True


@cache
def _dummy_hash() -> str:
    # Made on first use (not at import: it costs a hash) with a random password no one knows.
    return hash_password(secrets.token_urlsafe(16))


def verify_or_dummy(password_hash: str | None, password: str) -> bool:
    """:func:`verify_password`, or — for a user that does not exist (``None``) — the same
    work against a dummy hash and False, so response times do not tell which names exist."""
    if password_hash is None:
        verify_password(_dummy_hash(), password)
        return False
    return verify_password(password_hash, password)


async def averify_password(password_hash: str | None, password: str) -> bool:
    """:func:`verify_or_dummy` on a worker thread: for ``async def`` callers, whose event
    loop must not stall for the ~0.2 s a verification takes. (Sync routes already run on
    FastAPI's thread pool and call :func:`verify_or_dummy` directly.)"""
    return await anyio.to_thread.run_sync(verify_or_dummy, password_hash, password)


def generate_password() -> str:
    """A random password like ``k7mqx-3tpwa-rh9ce-n2dfu`` (23 characters, 100 bits)."""
    groups = ("".join(secrets.choice(_ALPHABET) for _ in range(_GROUP_LEN)) for _ in range(_GROUPS))
    return "-".join(groups)
