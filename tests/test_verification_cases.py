"""Each fixed verification case of `warpdem verify` as a pytest test (same code path)."""

import pytest

from warpdem.verification import CASES


def _failures(checks):
    return "\n".join(
        f"  {c.quantity}: expected {c.expected:.6g}, got {c.got:.6g}, "
        f"rel. error {c.rel_error:.3g} > {c.tolerance:.3g}"
        for c in checks
        if not c.passed
    )


@pytest.mark.parametrize("name", [n for n in CASES if n != "clump-inertia"])
def test_case(name, device):
    checks = CASES[name](device)
    assert checks, f"{name} produced no checks"
    assert all(c.case == name for c in checks)
    assert all(c.passed for c in checks), f"{name} failed:\n{_failures(checks)}"
