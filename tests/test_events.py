"""Hop detection on synthetic ballistic hops (known answers)."""

import numpy as np
import pandas as pd

from ramiel_lab.events import EVENT_COLUMNS, detect_hops, hop_summary

G = 9.81


def _hops(heights, dt=1e-3, stance_s=0.25, z0=0.8):
    t, z, c, ph = [], [], [], []
    now = 0.0
    for h in heights:
        for _ in range(int(stance_s / dt)):  # stance, chatter at the start
            t.append(now)
            z.append(z0)
            c.append(True)
            ph.append("stance")
            now += dt
        v = np.sqrt(2 * G * h)
        tf = 2 * v / G
        for k in range(int(tf / dt)):
            s = k * dt
            t.append(now)
            z.append(z0 + v * s - G * s * s / 2)
            c.append(False)
            ph.append("flight")
            now += dt
    for _ in range(200):
        t.append(now)
        z.append(z0)
        c.append(True)
        ph.append("stance")
        now += dt
    c = np.array(c)
    # contact chatter: a 5 ms bounce right after each touchdown
    td = np.flatnonzero(~c[:-1] & c[1:]) + 1
    for i in td:
        c[i + 3:i + 8] = False
    return pd.DataFrame({"t": t, "cog_z": z, "foot_contact": c, "phase": ph})


def test_counts_and_heights_from_contact_and_detector():
    heights = [0.3, 0.5, 0.4]
    ts = _hops(heights)
    for source in ("contact", "detector"):
        ev = detect_hops(ts, source)
        assert list(ev.columns) == EVENT_COLUMNS
        assert len(ev) == 3
        np.testing.assert_allclose(ev["cog_jump_height_m"], heights, atol=0.01)
        assert (ev["touchdown_t"] > ev["liftoff_t"]).all()
    s = hop_summary(detect_hops(ts))
    assert s["hop_count"] == 3 and abs(s["cog_jump_height_m"] - 0.5) < 0.01


def test_no_hops_and_empty():
    ts = pd.DataFrame({"t": np.arange(100) * 1e-3, "cog_z": 0.3, "foot_contact": True})
    assert len(detect_hops(ts)) == 0
    assert hop_summary(detect_hops(ts))["hop_count"] == 0
    assert len(detect_hops(ts.iloc[:0])) == 0
