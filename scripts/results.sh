#!/usr/bin/env bash
# Regenerate the numbers and figures of docs/RESULTS.md from the seed scenario:
# certify (text + JSON), 100 Monte Carlo runs per bound mode, 10^4 runs with the noise at its
# bounds, and the Fig. 6 comparison;
# and for docs/RELIABILITY.md the figures of one run with message loss and the loss sweeps
# (LOSS_RUNS runs per p, default 1000: 16-22 min per scenario, chunked, two side by side on
# the 2026-12-24 machine, 2-2.5 h on an earlier, slower one, see docs/PERFORMANCE.md "The
# realised-pattern recursion of the lossy Monte Carlo"; the committed sweeps say how many runs
# they used); the real-time run and benchmark of issue 15.
# Outputs go to docs/results/ (figures are committed so the docs render without a run).
set -euo pipefail
# shellcheck source=scripts/env.sh
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "${REPO_ROOT}"
bash scripts/setup.sh
out=docs/results
scenario=scenarios/paper.yaml
mkdir -p "${out}"
echo "+ dsn-nav certify ${scenario}"
dsn-nav certify "${scenario}" | tee "${out}/certify.txt"
dsn-nav certify "${scenario}" --json > "${out}/certify.json"
for bounds in tight oracle; do
  echo "+ dsn-nav montecarlo ${scenario} --runs 100 --bounds ${bounds}"
  dsn-nav montecarlo "${scenario}" --runs 100 --bounds "${bounds}" --out "${out}/mc_${bounds}"
done
echo "+ dsn-nav montecarlo ${scenario} --runs 100 --bounds paper --horizon 1500 (never fires)"
dsn-nav montecarlo "${scenario}" --runs 100 --bounds paper --horizon 1500 \
  --out "${out}/mc_paper"
# docs/RESULTS.md "Noise at its bounds": 10^4 runs with every noise element at its bound
# (--noise corner), computed in chunks of runs (constant memory, about 0.4 GB); its summary
# gives the bound violations (goal 0) and the largest error / bound ratios.
echo "+ dsn-nav montecarlo ${scenario} --runs 10000 --noise corner"
dsn-nav montecarlo "${scenario}" --runs 10000 --noise corner --out "${out}/mc_corner"
echo "+ dsn-nav compare ${scenario} --runs 100"
dsn-nav compare "${scenario}" --runs 100 --out "${out}/compare"
# README "Mission view": the seed mission over ROS, drawn from its bag as the shipped Foxglove
# layout shows it.
echo "+ scripts/launch.sh --out out/results_view; dsn-nav replay analyze ... --figures"
bash scripts/launch.sh --out out/results_view
dsn-nav replay analyze out/results_view/bag --figures --out out/results_view/analyze
mkdir -p "${out}/view"
cp out/results_view/analyze/view.png "${out}/view/view.png"
# docs/PERFORMANCE.md / RELIABILITY.md, real time: one seed mission at the scenario's own rate
# (100 Hz, one process per node: on a slow 2-core machine many values miss their rounds),
# drawn from its bag (which links lost values when, the error against the bound of the
# realised pattern), and the benchmark of the highest rate with >= 99 % of the steps on time,
# one process per node and with the sensors grouped by network.
echo "+ scripts/launch.sh --realtime --out out/results_realtime; replay analyze --figures"
bash scripts/launch.sh --realtime --out out/results_realtime
dsn-nav replay analyze out/results_realtime/bag --figures --out out/results_realtime/analyze
mkdir -p "${out}/realtime"
cp out/results_realtime/analyze/{summary.json,links_lost.png,error_vs_bound.png} \
  "${out}/realtime/"
echo "+ scripts/bench_realtime.sh"
bash scripts/bench_realtime.sh --out out/results_bench_realtime | tee "${out}/realtime/bench.txt"
echo "+ scripts/bench_realtime.sh --group network"
bash scripts/bench_realtime.sh --group network --out out/results_bench_realtime_grouped \
  | tee "${out}/realtime/bench_grouped.txt"
# docs/RELIABILITY.md: emulated message loss, the bound certified for the realised pattern.
loss_runs="${LOSS_RUNS:-1000}"
if (( loss_runs < 1000 )); then
  echo "warning: LOSS_RUNS=${loss_runs} < 1000 runs per p (the sweep the docs ask for)" >&2
fi
# docs/RELIABILITY.md "Message loss": one seed-scenario run at p = 0.2, which links lost values
# when and the errors against the bound certified for that pattern (the run's arrays stay in out/).
echo "+ dsn-nav simulate ${scenario} --loss 0.2 --figures --out out/results_loss_run"
dsn-nav simulate "${scenario}" --loss 0.2 --figures --out out/results_loss_run
mkdir -p "${out}/loss_run"
cp out/results_loss_run/{summary.json,links_lost.png,error_vs_bound.png} "${out}/loss_run/"
echo "+ dsn-nav losssweep ${scenario} --runs ${loss_runs}"
dsn-nav losssweep "${scenario}" --runs "${loss_runs}" --out "${out}/loss"
echo "+ dsn-nav losssweep scenarios/mixed.yaml --runs ${loss_runs}"
dsn-nav losssweep scenarios/mixed.yaml --runs "${loss_runs}" --out "${out}/loss_mixed"
echo "done: ${out}"
