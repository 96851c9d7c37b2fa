"""Which errors are the user's to fix: the classification of exceptions into input errors.

A design file that gives no result (it does not load, or its certification raised) becomes
an :class:`~pamcert.render.common.InputError` that the renderers show next to the results of
the other files. Exit code 2 either way; only the label differs.
"""

from __future__ import annotations

from pamcert.errors import DesignFileError, PamcertError
from pamcert.render.common import InputError

__all__ = ["input_error"]


def input_error(path: str, exc: BaseException) -> InputError:
    """The :class:`InputError` for an exception raised while loading or checking ``path``.

    A :class:`~pamcert.errors.DesignFileError` keeps its key and line; any other
    :class:`~pamcert.errors.PamcertError` is bad input; anything else is an internal error.

    Examples
    --------
    >>> e = input_error("g.toml", DesignFileError("expected a time", path="g.toml",
    ...                                            key="sampling.T", line=7))
    >>> e.one_line()
    'g.toml:7: sampling.T: expected a time'
    >>> input_error("g.toml", ZeroDivisionError("x")).label
    'INTERNAL ERROR'
    """
    if isinstance(exc, DesignFileError):
        return InputError(path=exc.path or path, message=exc.message, key=exc.key,
                          line=exc.line, column=exc.column)
    if isinstance(exc, PamcertError):
        return InputError(path=path, message=str(exc))
    return InputError(path=path, message=f"{type(exc).__name__}: {exc}", kind="internal")
