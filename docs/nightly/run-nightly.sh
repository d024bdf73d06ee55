#!/usr/bin/env bash
# One night of `replicate nightly` from a clean checkout, with its history kept (docs/NIGHTLY.md).
#   REPO      the checkout to update and run (default: this script's repository)
#   BRANCH    the branch to test (default: main)
#   NIGHTLY_HOME  where nightly/ lives, outside the checkout (default: $HOME/replicate-nightly)
#   KEEP_NIGHTS   run directories kept (default 14); history.csv is always kept whole
#   REPLICATE_NIGHTLY_ARGS  extra arguments, e.g. "--workers 4 --papers drqv2 drq"
set -uo pipefail
REPO=${REPO:-$(cd "$(dirname "$0")/../.." && pwd)}
BRANCH=${BRANCH:-main}
NIGHTLY_HOME=${NIGHTLY_HOME:-$HOME/replicate-nightly}
KEEP_NIGHTS=${KEEP_NIGHTS:-14}
mkdir -p "$NIGHTLY_HOME/logs"
log="$NIGHTLY_HOME/logs/$(date +%Y-%m-%d).log"
exec >>"$log" 2>&1
echo "== $(date -Is) nightly of $REPO ($BRANCH)"
cd "$REPO" || exit 2
git fetch -q origin "$BRANCH" && git checkout -q --detach "origin/$BRANCH" || echo "git update failed: testing the checkout as it is"
echo "commit $(git rev-parse --short HEAD)"
pip install -q -e . >/dev/null || { echo "install failed"; echo "install-failed $(date -Is)" >"$NIGHTLY_HOME/LAST_STATUS"; exit 2; }
# shellcheck disable=SC2086
replicate nightly --out "$NIGHTLY_HOME/nightly" ${REPLICATE_NIGHTLY_ARGS:-}
code=$?
# The slow unit tests (pytest -m slow): per-commit CI leaves them out because .ci/tiers runs the
# same claims (the lr=0 controls) in full; they run here so they still run somewhere.
python -m pytest -q -m slow -p no:cacheprovider || { echo "slow tests failed"; [ "$code" = 0 ] && code=1; }
echo "exit $code $(git rev-parse --short HEAD) $(date -Is)" >"$NIGHTLY_HOME/LAST_STATUS"
# keep the newest KEEP_NIGHTS night directories (named YYYY-MM-DD); history.csv stays
ls -1d "$NIGHTLY_HOME"/nightly/[0-9][0-9][0-9][0-9]-[0-9][0-9]-[0-9][0-9] 2>/dev/null | sort | head -n -"$KEEP_NIGHTS" | xargs -r rm -rf
echo "== exit $code"
exit $code
