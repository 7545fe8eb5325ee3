#!/usr/bin/env bash
# Rebuild the plotly.js bundles the reports embed, from the npm registry (run by hand when
# plotly's Python package moves to another plotly.js: the versions must match, see
# test_reports.py::test_plotly_bundles_match_the_python_package_and_cannot_close_their_script).
#   tools/plotly_bundles/build.sh      writes sinaflex_master_analysis/reports/js/*.min.js
# Needs node and npm. plotly.js's full bundle (in plotly's Python package) parses and runs
# in 2-5 s on a loaded 2-core machine before a figure can draw; these hold only the trace
# types the reports use (docs/performance.md).
set -euo pipefail
HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
OUT="$HERE/../../src/sinaflex_master_analysis/sinaflex_master_analysis/reports/js"
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
cp "$HERE/package.json" "$HERE/build.js" "$WORK/"
(cd "$WORK" && npm install --no-audit --no-fund --loglevel=error >/dev/null && node build.js "$OUT")
cp "$WORK/node_modules/plotly.js/LICENSE" "$OUT/LICENSE.plotly.js.txt"
