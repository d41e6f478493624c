"""The committed banks never go stale: a fresh build of each config agrees with its bank.

Same representatives and assignment, gap matrix within 1e-6, QP matrices within 1e-9
(tolerances in conftest.TOL). Rebuilding uses the config stored in the bank itself, so
the check also covers the config round trip. Slow: two full 100-model SDP builds and two
121-model Hamiltonian builds.
"""

from pathlib import Path

import numpy as np
import pytest

from bankc.compile.config import default_config_text, load_config
from bankc.compile.pipeline import build_bank

from conftest import TOL
from helpers.h5 import read_bank_h5

ROOT = Path(__file__).resolve().parents[1]
NAMES = ("paper", "tuned", "tuned-odd", "flight", "flight-m4")
BANKS = {n: ROOT / "banks" / f"{n}.h5" for n in NAMES}
CONFIGS = {n: ROOT / "examples" / f"{n}.toml" for n in NAMES}
QP_KEYS = ["A", "B", "Q", "R", "P", "Phi", "Gamma", "H", "F", "K0", "u_min", "u_max"]


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(BANKS))
def test_fresh_build_matches_committed_bank(name, tmp_path):
    committed, _ = read_bank_h5(BANKS[name])
    cfg = load_config(CONFIGS[name])
    # the bank was built from exactly this config
    assert committed["/provenance/config_toml"] == cfg.to_toml()
    fresh, _ = read_bank_h5(build_bank(cfg, tmp_path / "fresh.h5", jobs=2, progress=False).path)
    for key in ("/reduction/representatives", "/reduction/assignment"):
        np.testing.assert_array_equal(fresh[key], committed[key], err_msg=key)
    np.testing.assert_allclose(fresh["/gap/matrix"], committed["/gap/matrix"], rtol=0,
                               atol=TOL["golden_gap"])
    for k in QP_KEYS:
        key = f"/controllers/{k}"
        scale = max(1.0, np.abs(committed[key]).max())
        np.testing.assert_allclose(fresh[key], committed[key], rtol=0, atol=TOL["golden_qp"] * scale,
                                   err_msg=key)


def test_paper_bank_is_the_default_config():
    committed, root = read_bank_h5(BANKS["paper"])
    assert root["format"] == "bankc-bank"
    assert committed["/provenance/config_toml"] == load_config(None).to_toml()
    assert (ROOT / "examples" / "paper.toml").read_text() == default_config_text()
