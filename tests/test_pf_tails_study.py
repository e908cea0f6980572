"""The P(f)-tails study's 4D packing at a chosen contact number, and its claims against the literature."""

import importlib.util
from pathlib import Path

import pytest

PATH = Path(__file__).resolve().parents[1] / "studies" / "pf_tails.py"


@pytest.fixture(scope="module")
def study():
    spec = importlib.util.spec_from_file_location("pf_tails_study", PATH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_jammed_at_z_reaches_the_contact_number(study):
    net, p = study.jammed_at_z(32, 4, 16.0)
    # a contact moves z by 2 / n = 0.0625: the bisection lands within its tolerance
    assert abs(study.contact_number(net) - 16.0) <= study.Z_TOLERANCE
    assert study.PRESSURE_BRACKET_4D[0] < p < study.PRESSURE_BRACKET_4D[1]
    assert study.contact_number(net) == pytest.approx(2 * net.n_contacts / net.n_grains)


def _summary(z, b, sem):
    fits = [{"seed": s, "b": b, "fit_range": [1.5, 8.0], "seconds": 1.0} for s in range(3)]
    return {"system": "jammed4d", "contact": 3, "variables": 800, "z": z, "b_mean": b, "b_sem": sem, "fits": fits}


def test_4d_claim_compares_only_at_the_literature_z(study):
    # at z = 20.9: (1.55 - 1.4) / hypot(0.05, 0.1) = 1.34 standard errors -> agrees
    text = study.claims_text([_summary(20.9, 1.55, 0.05)], "test")
    assert "literature b 1.4 +- 0.1: AGREES (+1.3 standard errors)" in text
    # far from that z the 4D value is not the reference
    text = study.claims_text([_summary(10.2, 1.64, 0.05)], "test")
    assert "not this z: no comparison" in text and "AGREES" not in text
    assert "b > 1: faster than exponential" in text
    # a clear miss at the literature's z
    text = study.claims_text([_summary(21.0, 2.0, 0.05)], "test")
    assert "DOES NOT AGREE" in text
