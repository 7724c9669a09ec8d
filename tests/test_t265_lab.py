"""The T265 as it works under ``plant=lab`` (issue 14 item 1): its pose in its own
odometry frame (origin: the seated start-up pose), 6 ms late at 200 Hz; the robot adds its
known seated gimbal height and extrapolates the stamped pose, so the CoG jump it measures
(take-off to apex, at its own detector's instants) is the true one (contact-timed, the
simulator's CoG) to within the noise — the paper's argument (Sec. V-A) — while the T265's
own frame reads the take-off one seated height lower (the paper's "offset").

Measured (seeds 0-3, docs/events.md): sensed − true CoG jump −4…+3 mm at 1 m, +1…+12 mm
at 2 m; take-off within 14 mm.
"""

from __future__ import annotations

from pathlib import Path

import pyarrow.parquet as pq
import pytest

from ramiel_lab.runner import compose_config, run_trial

pytestmark = pytest.mark.slow

#: sensed − true, per jump: T265 noise (2 mm) and its extrapolation over the sample's age,
#: the robot's event instants (±2 ms at take-off) at the CoG's 4-6 m/s (measured: ≤ 12 mm)
JUMP_TOL_M = 0.02


@pytest.fixture(scope="module")
def lab_root(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("t265_lab")


@pytest.mark.parametrize("height", [1.0, 2.0])
def test_sensed_jump_equals_the_true_one_under_lab(lab_root, height):
    cfg = compose_config([f"results_dir={lab_root}", "plant=lab", "trial=high_jump",
                          f"trial.commanded_height={height}", "seed=2"])
    d = run_trial(cfg, echo=lambda *a: None).run_dir
    s = pq.read_table(d / "summary.parquet").to_pylist()[0]
    assert s["hop_count"] == 1 == s["hop_count_true"], s["status_reason"]
    side = {c: (s[c], s[c[:-2] + "_true_m"]) for c in
            ("takeoff_cog_height_m", "apex_cog_height_m", "cog_jump_height_m")}
    print(f"\n{height} m (sensed, true):", side)
    for c, (sensed, true) in side.items():
        assert abs(sensed - true) < JUMP_TOL_M, (c, sensed, true)
    # the T265's own frame: the take-off one seated gimbal height (0.336 m) lower
    assert s["t265_origin_height_m"] == pytest.approx(0.336)
    assert s["takeoff_cog_height_t265_m"] == pytest.approx(
        s["takeoff_cog_height_m"] - 0.336, abs=1e-9)
    assert 0.45 < s["takeoff_cog_height_t265_m"] < 0.65
    # the robot's instants, against the simulator's contact
    assert abs(s["liftoff_error_ms"]) <= 5 and abs(s["touchdown_error_ms"]) <= 5
