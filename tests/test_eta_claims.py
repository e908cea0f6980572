"""The eta-vs-mu claims say which packings' chains missed their targets and which have none yet."""

import importlib.util
import sys
from pathlib import Path

import pandas as pd

STUDIES = Path(__file__).resolve().parents[1] / "studies"


def _claims():
    sys.path.insert(0, str(STUDIES))        # the study's helper modules import each other by name
    try:
        spec = importlib.util.spec_from_file_location("eta_claims_study", STUDIES / "_eta_claims.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(STUDIES))
    return module


def test_short_and_pending_chains_are_told_apart():
    claims = _claims()
    NOT_RUN_YET = claims.NOT_RUN_YET           # the marker the study writes for a packing not rerun yet

    rows = pd.DataFrame({
        "mu": [0.0, 0.001, 0.001, 0.01, 0.1],
        "sampler_ok": [True, False, False, False, True],
        "sampler": ["ok", "time limit 3600 s spent: max R-hat 1.016 >= 1.01", f"{NOT_RUN_YET} at ESS 200",
                    f"{NOT_RUN_YET} at ESS 200", "ok"],
    })
    note = claims._short_chains(rows)
    assert note == "; chains short of their targets left out at mu = 0.001; no chains yet at mu = 0.001, 0.01"
    assert claims._short_chains(rows[rows["sampler_ok"]]) == ""
