#!/usr/bin/env bash
# CI: the example plugin from a fresh virtual environment. Installs torch==2.13.0 (CPU, pinned),
# then dogma-bench from this checkout (a wheel, not editable: the recipes must come from the
# installed package), then this plugin; runs the README's five commands in an empty folder.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
PYTHON=${PYTHON:-python3}
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
start=$SECONDS

"$PYTHON" -m venv "$work/venv"
pip=("$work/venv/bin/python" -m pip install --quiet --disable-pip-version-check)
"${pip[@]}" "torch==2.13.0"
# dogma-bench from a copy of the checkout's files (links kept: the recipes and baselines are
# links into the package), so that building the wheel leaves nothing in the checkout
mkdir "$work/src"
if git -C "$repo" rev-parse --is-inside-work-tree > /dev/null 2>&1; then
    (cd "$repo" && git ls-files -z --cached --others --exclude-standard | tar --null -T - -cf -) | tar -C "$work/src" -xf -
else
    tar -C "$repo" --exclude=./.venv --exclude=./.git --exclude=./build --exclude='*.egg-info' -cf - . | tar -C "$work/src" -xf -
fi
"${pip[@]}" "$work/src"
"${pip[@]}" "$work/src/examples/plugin-model"
echo "run_ci: fresh venv ready in $((SECONDS - start)) s"

# the README's five commands, exactly: the bash block after the "the five commands" marker
"$work/venv/bin/python" - "$here/README.md" > "$work/commands.sh" <<'PY'
import sys
text = open(sys.argv[1], encoding="utf-8").read()
block = text.split("<!-- the five commands -->", 1)[1].split("```bash\n", 1)[1].split("```", 1)[0]
commands = [line for line in block.splitlines() if line.strip()]
assert len(commands) == 5, f"the README lists {len(commands)} commands, not 5"
print("\n".join(commands))
PY

mkdir "$work/run"
cd "$work/run"
export PATH="$work/venv/bin:$PATH" OMP_NUM_THREADS=1
models="$(dogma-bench models)"  # (not piped into grep -q: under pipefail its early exit would fail the pipe)
grep -q "^tinynet " <<< "$models" || { echo "run_ci: tinynet is not listed by dogma-bench models:"; echo "$models"; exit 1; }
bash -euxo pipefail "$work/commands.sh" 2>&1 | tee "$work/log.txt"
grep -q "passes every check of a submission" "$work/log.txt"
test -f report/metrics.json && test ! -e leaderboard
echo "run_ci: the plugin's five commands passed in $((SECONDS - start)) s"
