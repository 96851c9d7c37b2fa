"""The unit table of pamcert.design.units holds pint's own answers, and changes no result.

Every entry is compared with pint's parser to the bit; every value and every error message of
a corpus of quantities is the same with the table and without it (all through pint).
"""

from __future__ import annotations

import pytest

from pamcert.design import units
from pamcert.design.units import KINDS, QuantityError, to_si


@pytest.mark.parametrize("text", sorted(units._KNOWN_UNITS))
def test_each_entry_is_what_pint_answers(text):
    factor, powers = units._KNOWN_UNITS[text]
    pint_factor, pint_powers = units._pint_unit_base(text, "length", text)
    assert factor == pint_factor  # bit for bit: the SI values must not move by an ulp
    assert {k: p for k, p in powers.items() if p} == {k: p for k, p in pint_powers.items() if p}


CORPUS = [f"{x} {u}" for x in ("1", "-2.5", "30", "1e-3")
          for u in (*units._KNOWN_UNITS, "deg / s", "degree", "radian/second**2", "inch",
                    "lbf", "mbar", "psi", "rad/min", "kPa^2", "furlong", "blob", "m s")]


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_values_and_errors_are_the_same_without_the_table(kind, monkeypatch):
    def outcome(text):
        try:
            return ("value", to_si(text, kind))
        except QuantityError as exc:
            return ("error", exc.message)

    with_table = [outcome(t) for t in CORPUS]
    monkeypatch.setattr(units, "_KNOWN_UNITS", {})
    without = [outcome(t) for t in CORPUS]
    assert with_table == without
    assert any(o[0] == "value" for o in with_table) or kind == "dimensionless"
