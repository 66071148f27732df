"""dercoord's exception classes: the ones the C++ core raises, re-exported.

There is one hierarchy for C++ and Python: ``Error`` is the base, ``InputError`` (a field of the
input is bad; its ``path`` attribute is the JSON-style path, e.g. ``households[12].ev.s_kva``) and
``TopologyError`` (the network is not radial, or has an island) derive from it. The case checks
(``dercoord.case``) and the importers raise these same classes, so callers catch one type per
kind of problem wherever it was found: a bad field is an ``InputError``, a network that cannot be
handled a ``TopologyError``. They derive from ``Exception``, not ``ValueError``.

There are no fallback classes: without the compiled ``dercoord._core`` module the package cannot
work, and a second, look-alike hierarchy would make ``except InputError`` miss the real errors.
"""
try:
    from dercoord._core import Error, InputError, TopologyError
except ImportError as exc:  # fail loudly, with the fix
    raise ImportError(
        "dercoord._core (the compiled C++ core) cannot be imported: install the package with "
        "`pip install .` from the repository root, which builds it"
    ) from exc

__all__ = ["Error", "InputError", "TopologyError", "input_error"]


def input_error(path: str, reason: str) -> InputError:
    """An InputError for a field found bad in Python, shaped like the core's: the message
    ``"<path>: <reason>"`` and the ``path`` attribute."""
    error = InputError(f"{path}: {reason}")
    error.path = path
    return error
