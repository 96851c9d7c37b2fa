"""The commented example design (``pamcert init``): the Table 2 design of Xu et al. 2025.

The text is the packaged file ``pamcert/design/example.toml``, read with
:mod:`importlib.resources`.

Examples
--------
>>> example_design_text().splitlines()[0][:30]
'# pamcert design file (schema '
"""

from __future__ import annotations

import functools
from importlib import resources

__all__ = ["example_design_text"]


@functools.cache
def example_design_text() -> str:
    """The text of the commented example design file (schema 1).

    Returns
    -------
    str
        A valid design file: every key is present with a comment on its unit and meaning.
    """
    return resources.files("pamcert.design").joinpath("example.toml").read_text(encoding="utf-8")

