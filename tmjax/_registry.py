"""Process-wide record of user registrations (wind fields, missiles).

Compiled programs are stored on disk keyed by the case's *names* (``tmjax._compile_cache``):
a name bound by a user in one process may mean something else in the next, so while any
user registration exists the stored traced programs are bypassed (XLA's own persistent
cache, keyed by the compiled HLO itself, stays in use and is always safe).
"""

_NAMES: set = set()


def note_user_registration(name: str) -> None:
    """Record that ``name`` was bound by a user in this process."""
    _NAMES.add(name)


def any_user_registrations() -> bool:
    """True once anything was registered by a user in this process."""
    return bool(_NAMES)
