"""Each bond verification case (warpdem.verification.bond.BOND_CASES) as a pytest test."""

import pytest

from warpdem.verification.bond import BOND_CASES


def _failures(checks):
    return "\n".join(
        f"  {c.quantity}: expected {c.expected:.6g}, got {c.got:.6g}, "
        f"rel. error {c.rel_error:.3g} > {c.tolerance:.3g}"
        for c in checks
        if not c.passed
    )


@pytest.mark.parametrize("name", list(BOND_CASES))
def test_bond_case(name, device):
    checks = BOND_CASES[name](device)
    assert checks, f"{name} produced no checks"
    assert all(c.case == name for c in checks)
    assert all(c.passed for c in checks), f"{name} failed:\n{_failures(checks)}"
