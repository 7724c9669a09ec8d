"""Plot one hop trial folder (CoG height with flights, slide truth vs EKF, rope tensions).

    python docs/plot_hop_trial.py runs/<trial-id> out.png      (needs matplotlib)
"""
import sys
import matplotlib; matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pandas as pd
d = sys.argv[1]
ts = pd.read_parquet(f"{d}/timeseries.parquet"); ev = pd.read_parquet(f"{d}/events.parquet")
fig, ax = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
ax[0].plot(ts.t, ts.cog_z, label="CoG z (sim truth)")
for _, e in ev.iterrows():
    ax[0].axvspan(e.liftoff_t, e.touchdown_t, color="C1", alpha=0.15)
ax[0].set_ylabel("CoG height [m]"); ax[0].legend(loc="upper right")
ax[0].set_title(f"continuous_hop, {len(ev)} hops (shaded: flight from foot-contact truth)")
ax[1].plot(ts.t, ts.q_true_slide, label="slide truth"); ax[1].plot(ts.t, ts.q_est_slide, "--", label="slide EKF")
ax[1].set_ylabel("slide [m]"); ax[1].legend(loc="upper right")
for i in range(6):
    ax[2].plot(ts.t, ts[f"tension_meas_{i}"], lw=0.8, label=f"wire {i}")
ax[2].set_ylabel("rope tension [N]"); ax[2].set_xlabel("t [s]"); ax[2].legend(ncol=6, fontsize=7, loc="upper right")
fig.tight_layout(); fig.savefig(sys.argv[2], dpi=80)
