"""Does stopping at the first fit judged within the tolerance pick lucky under-predictions?

Simulated tumbling runs (two minutes at 1 rev/s, 100 Hz) are pushed into magcal.LiveCalibrator
25 samples at a time (0.25 s, the CLI's re-fit interval at 100 Hz) and re-fitted after each push;
a session stops once CONFIRM successive fits are within the tolerance (the core's rule,
CONFIRMING_FITS, is 2). Printed: the true RMS error of |h_c| over the whole sphere (against the
simulator's truth) over the tolerance, the samples at the stop, and the predicted over the true
error, over the seeds that stopped.

    python studies/live_stopping.py [TOLERANCE_NT] [NOISE_NT] [CONFIRM] [SEEDS]
"""
import sys
import numpy as np
import magcal

def fib(n):
    i = np.arange(n)
    z = 1 - (2 * i + 1) / n
    r = np.sqrt(1 - z * z)
    p = np.pi * (3 - np.sqrt(5)) * i
    return np.column_stack([r * np.cos(p), r * np.sin(p), z])

D = fib(2000)

def true_error(cal, truth):
    w = D * truth.field
    raw = np.linalg.solve(truth.matrix, w.T).T + truth.offset
    h = cal.apply(raw)
    return np.sqrt(np.mean((np.linalg.norm(h, axis=1) - cal.field) ** 2))

tol = float(sys.argv[1]) if len(sys.argv) > 1 else 0.05
noise = float(sys.argv[2]) if len(sys.argv) > 2 else 1.0
confirm = int(sys.argv[3]) if len(sys.argv) > 3 else 1
seeds = int(sys.argv[4]) if len(sys.argv) > 4 else 60
ratios, ns, pred = [], [], []
for seed in range(1, seeds + 1):
    sim = magcal.simulate(duration=120, rate=100, noise=noise, seed=seed)
    live = magcal.LiveCalibrator(tolerance=tol)
    streak = 0
    for k in range(0, len(sim.samples), 25):
        live.push(sim.samples[k:k + 25])
        live.refit()
        streak = streak + 1 if live.within_tolerance else 0
        if streak >= confirm:
            break
    if streak < confirm:
        continue
    cal = live.latest
    e = true_error(cal, sim.truth)
    ratios.append(e / tol); ns.append(len(live)); pred.append(cal.uncertainty["rms"] / e)
r = np.array(ratios)
print(f"tol {tol} nT, noise {noise}, confirm {confirm}: {len(r)} stopped; true/tol median {np.median(r):.2f}, "
      f">1: {np.mean(r > 1):.0%}, >1.5: {np.mean(r > 1.5):.0%}, >2: {np.mean(r > 2):.0%}, max {r.max():.2f}; "
      f"samples median {int(np.median(ns))}; predicted/true median {np.median(pred):.2f}")
