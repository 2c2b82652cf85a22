#!/usr/bin/env bash
# The one-call GPU check: prints one Markdown table of every CUDA figure in docs/performance.md.
#
#   benchmarks/gpu_check.sh                       # on a machine with CUDA (about 5-8 minutes)
#   benchmarks/gpu_check.sh --dry-run             # every step at toy size on the CPU (what CI runs)
#   benchmarks/gpu_check.sh --wheels .whl --out /tmp/check
#
# On a bare machine that has torch but not hl's other dependencies, pass a folder of wheels
# (--wheels DIR, or $HL_GPU_WHEELS): they are installed into a private folder first. hl itself is
# installed (editable, no dependencies) when its entry points are missing. Every step runs with a
# hard timeout and becomes one row of the table, whatever happens to it (benchmarks/gpu_check.py).
set -u
cd "$(dirname "$0")/.." || exit 2
PY=${PYTHON:-$(command -v python || command -v python3)}
wheels=${HL_GPU_WHEELS:-}
args=()
while [ $# -gt 0 ]; do
  case "$1" in
    --wheels) wheels=$2; shift 2 ;;
    *) args+=("$1"); shift ;;
  esac
done
if [ -n "$wheels" ] && ls "$wheels"/*.whl >/dev/null 2>&1; then
  site=${TMPDIR:-/tmp}/hl-gpu-site
  "$PY" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target "$site" "$wheels"/*.whl \
    && export PYTHONPATH="$site${PYTHONPATH:+:$PYTHONPATH}" \
    || echo "gpu_check: installing the wheels of $wheels failed; going on without them" >&2
fi
if ! "$PY" -c "from importlib.metadata import entry_points as e; import sys; sys.exit(not any(x.name == 'highlight' for x in e(group='hl.batch_jobs')))" 2>/dev/null; then
  "$PY" -m pip install -q --no-deps --no-build-isolation --no-index -e . >&2 \
    || echo "gpu_check: could not install hl (pip install --no-deps -e .); the steps that need it will say so" >&2
fi
exec "$PY" benchmarks/gpu_check.py "${args[@]+"${args[@]}"}"
