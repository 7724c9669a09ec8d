#!/bin/sh
# Mutation testing with mutmut; configuration in [tool.mutmut] of pyproject.toml, results
# and how to read them in docs/testing.md.
#
#   scripts/mutation.sh                     every configured module, from scratch
#   scripts/mutation.sh ramiel_lab.kinematics [MODULE ...]
#                                           re-run only these modules' mutants (the other
#                                           modules' results in mutants/ are kept)
#   scripts/mutation.sh --summary           only print the per-module table of the last run
#
# MUTMUT_CHILDREN (default 1) is mutmut's --max-children: parallel mutant workers.
# A module is a dotted name as mutmut names mutants (path with / -> ., no .py); it must be
# in [tool.mutmut] source_paths.
set -eu
cd "$(dirname "$0")/.."
MUTMUT=${MUTMUT:-.venv/bin/mutmut}
PYTHON=${PYTHON:-.venv/bin/python}
CHILDREN=${MUTMUT_CHILDREN:-1}

if [ "${1:-}" != "--summary" ]; then
    start=$(date +%s)
    if [ $# -eq 0 ]; then
        rm -rf mutants
        "$MUTMUT" run --max-children "$CHILDREN"
    else
        patterns=""
        for module in "$@"; do
            patterns="$patterns $module.*"
        done
        # shellcheck disable=SC2086  # one glob per module, expanded by mutmut, not the shell
        set -f
        "$MUTMUT" run --max-children "$CHILDREN" $patterns
        set +f
    fi
    echo "mutation run: $(( $(date +%s) - start )) s with --max-children $CHILDREN"
fi

# Per-module table (killed / survived / timeout / no tests, score).
"$MUTMUT" results --all True | "$PYTHON" scripts/mutation_summary.py
