#!/usr/bin/env bash
# The Torus row of the paper's Table 1 (MATH.md §11.1, issue 11): runs jobs/paper/torus-optimise.toml
# in a release build (the authors' torus_symmetric flat layout, a spline design fitted to it,
# 22-fold symmetric optimisation with the torus example's weights) and prints our row next to the
# paper's, the fit residual, the initial deployed state against the authors' stored one, and the
# optimised state's target deviation against the authors' stored optimum.
# Usage: scripts/reproduce-torus.sh [OUT]   (default OUT: results/paper)
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-results/paper}"
cargo build --release --quiet
target/release/cshell-batch run jobs/paper/torus-optimise.toml --out "$out" --force
python3 - "$out/torus-optimise" <<'PY'
import gzip, json, math, sys
d = sys.argv[1]
m = json.load(open(f"{d}/metrics.json"))
o, fit = m["optimisation"], m.get("design_fit") or {}
def mmss(s):
    return f"{int(s // 60):02d}:{s % 60:04.1f}"
print("| Model | #J | #R | n_q | Sim. Time | Opt. Time | Tgt. Fit. (%) | Final En. (%) | Final Obj. (%) | mean dev. (% l0_T) | machine |")
print("|---|---|---|---|---|---|---|---|---|---|---|")
mach = m["machine"]
print(f"| Torus, ours | {m['num_joints']} | {m['num_rods']} | {m['n_q']} | {mmss(m['sim_time_s'])} | {mmss(m['opt_time_s'])} "
      f"| {m['target_fit_percent']:.2f} | {m['final_energy_percent']:.2f} | {m['final_objective_percent']:.2f} "
      f"| {m['target_deviation']['percent']['mean']:.3f} | {mach['cpu']}, {mach['threads']} threads |")
print("| Torus, paper | 242 | 44 | 62 | 00:42 | 19:40 | 10.71 | 14.20 | 5.26 | 0.274 (authors' stored optimum) | Threadripper 3990X, 12 optimiser threads |")
print()
print(f"optimiser: {o['status']}, {o['iterations']} iterations, {o['evaluations']} evaluations ({o['failed_evaluations']} failed), "
      f"{o['ms_per_evaluation']:.0f} ms and {o['newton_iterations_per_evaluation']:.2f} Newton iterations per evaluation; "
      f"energy {o['initial_energy']:.3f} -> {o['final_energy']:.3f}, target angle {o['initial_target_angle']:.4f} -> {o['final_target_angle']:.4f}")
print(f"design fit: n_q {fit.get('n_q')} ({fit.get('interior_control_points')} interior control points per segment), "
      f"{fit.get('iterations')} iterations, rest curvature max {fit.get('kappa_max_abs', float('nan')):.2e} rms {fit.get('kappa_rms', float('nan')):.2e}, "
      f"length max {fit.get('length_max_abs', float('nan')):.2e} rms {fit.get('length_rms', float('nan')):.2e}")
stored = json.load(gzip.open("tests/data/torus_symmetric/deployed_initial.json.gz"))
ours = json.load(open(f"{d}/initial_deployed.json"))["joint_positions"]
pts = [j["pos"] for j in stored["joints"]]
lo = [min(p[k] for p in pts) for k in range(3)]
hi = [max(p[k] for p in pts) for k in range(3)]
diag = math.dist(lo, hi)
dev = [math.dist(a, b) for a, b in zip(ours, pts)]
# Without target joints the initial deployment's attraction only pulls to the surface, which is
# rotationally symmetric about the torus axis: compare also in cylindrical (r, z) about the axis
# through the stored joints' centroid, which that rotation leaves unchanged.
cx = sum(p[0] for p in pts) / len(pts)
cy = sum(p[1] for p in pts) / len(pts)
rz = lambda p: (math.hypot(p[0] - cx, p[1] - cy), p[2])
dev_rz = [math.dist(rz(a), rz(b)) for a, b in zip(ours, pts)]
e_ours = json.load(open(f"{d}/initial_deployed.json"))["elastic_energy"]["total"]
print(f"initial deployed state of the fitted design vs the authors' stored one: joints max {100 * max(dev) / diag:.3f} %, "
      f"RMS {100 * math.sqrt(sum(x * x for x in dev) / len(dev)) / diag:.3f} % of the bounding-box diagonal; "
      f"in (r, z) about the axis max {100 * max(dev_rz) / diag:.3f} %, RMS {100 * math.sqrt(sum(x * x for x in dev_rz) / len(dev_rz)) / diag:.3f} %; "
      f"energy {e_ours:.4f} (stored {stored['derived']['elastic_energy']['total']:.4f})")
def stored_percent(path):
    t = json.load(gzip.open(path))["derived"]["target_deviation"]
    return {k: 100 * t["report"][k] / t["target_bbox_diagonal"] for k in ("mean", "max")}
opt = stored_percent("tests/data/torus_symmetric/deployed_optimized.json.gz")
ini = stored_percent("tests/data/torus_symmetric/deployed_initial.json.gz")
td = m["target_deviation"]["percent"]
print(f"target deviation (% of l0_T): ours optimised mean {td['mean']:.3f} max {td['max']:.3f}; "
      f"authors' stored optimum mean {opt['mean']:.3f} max {opt['max']:.3f} (their initial state: mean {ini['mean']:.3f} max {ini['max']:.3f})")
print(f"re-deployment of the optimised design from its flat state vs the optimiser's state: {o['redeployment_difference_percent']:.2f} % of the bounding box")
PY
