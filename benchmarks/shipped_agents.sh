#!/usr/bin/env bash
# Re-measure every number that depends on the shipped agents, from the repository root:
#   the README results table, the report-truth, report-quality and faithfulness JSONs, the language-use
#   bench, figures/.
# Usage: bash benchmarks/shipped_agents.sh   (PY=... to use another interpreter; about 15-25 minutes on 2 cores)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
R=benchmarks/results
lx() { "$PY" -m lana_explain.cli "$@"; }
into() { local out=$1; shift; "$@" > "$out.tmp" && mv "$out.tmp" "$out"; }   # nothing half-written

lx table --readme README.md
tmp=$(mktemp -d)
into $R/report_truth_val_unseen_sample30.json lx explain --agent mt --compare st --split val_unseen --sample 30 --seed 0 \
  --no-attention --out "$tmp/explain" --json          # the issue's command: summary.json's report_truth per agent
rm -rf "$tmp"
into $R/reports_mt_val_unseen_sample100.json lx reports --agent mt --split val_unseen --sample 100 --seed 0 --guard --json
into $R/reports_st_val_unseen_sample100.json lx reports --agent st --split val_unseen --sample 100 --seed 0 --guard --json
into $R/faithfulness_mt_val_unseen_20.json lx faithfulness --agent mt --split val_unseen --limit 20 --json
into $R/faithfulness_mt_val_unseen_20_views.json lx faithfulness --agent mt --split val_unseen --limit 20 --subject views --json
OMP_NUM_THREADS=1 "$PY" benchmarks/bench_language_use.py --out $R/language_use.json
lx figures --out figures/
echo "done: README.md results table, $R/{report_truth,reports,faithfulness,language_use}*.json, figures/"
