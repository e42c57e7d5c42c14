#!/usr/bin/env bash
# Mutation testing: apply each deliberate bug of tools/mutants.txt to a scratch copy of the
# repository, rebuild only the test binary that should kill it, run that binary, and report a
# table: killed (the test failed), SURVIVED (the test passed with the bug in), or an error
# (anchor not found, or the mutant did not compile: the list is stale, fix it).
#
# Usage: bash tools/mutants.sh [name-filter]     (from any checkout; needs cmake, Catch2, Eigen)
#   MUTANT_JOBS=1      parallel compile jobs (default 1: the build machine is shared)
#   MUTANT_KEEP=1      keep the scratch directory (printed) instead of deleting it
# The scratch copy is every tracked and untracked-but-not-ignored file of the working tree (so
# uncommitted work is tested too; from a fresh clone it is the clone), built in its own Release
# directory. Before any mutant, each test binary the list names is built and run unmutated and
# must pass, otherwise a "killed" would mean nothing. Exit status: 0 iff every mutant is killed.
# Runtime: about one incremental build of one test binary per mutant (Release, -j1: 1-4 min each).
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
list="$repo/tools/mutants.txt"
filter="${1:-}"
jobs="${MUTANT_JOBS:-1}"
[ -f "$list" ] || { echo "mutants.sh: $list not found" >&2; exit 2; }

scratch="$(mktemp -d /tmp/cp-mutants.XXXXXX)"
cleanup() { if [ "${MUTANT_KEEP:-0}" = 1 ]; then echo "scratch kept: $scratch"; else rm -rf "$scratch"; fi; }
trap cleanup EXIT
src="$scratch/src" build="$scratch/build" pristine="$scratch/pristine"
mkdir -p "$src" "$pristine"
(cd "$repo" && git ls-files -z --cached --others --exclude-standard | while IFS= read -r -d '' f; do
   [ -f "$f" ] && printf '%s\0' "$f"; done | tar --null -T - -cf -) | tar -xf - -C "$src"
echo "scratch copy: $src ($(cd "$src" && find . -type f | wc -l) files)"

# The mutant list: blocks separated by a line "---"; each block has lines
#   name: <short name>      file: <path in the repo>      test: <test target>
#   old: <<<                (the exact text, one or more lines, ended by a line ">>>")
#   new: <<<                (its replacement, ended by ">>>")
python3 - "$list" "$scratch/mutants.json" <<'EOF'
import json, sys
text = open(sys.argv[1]).read()
mutants, cur, key, buf = [], {}, None, []
for line in text.split("\n"):
    if key is not None:
        if line == ">>>":
            cur[key] = "\n".join(buf); key, buf = None, []
        else:
            buf.append(line)
        continue
    if line.startswith("#") or not line.strip():
        continue
    if line == "---":
        if cur: mutants.append(cur)
        cur = {}
        continue
    k, _, v = line.partition(":")
    v = v.strip()
    if v == "<<<":
        key = k.strip()
    else:
        cur[k.strip()] = v
if cur: mutants.append(cur)
for m in mutants:
    for f in ("name", "file", "test", "old", "new"):
        if f not in m: sys.exit("mutants.txt: mutant %r lacks %r" % (m.get("name"), f))
json.dump(mutants, open(sys.argv[2], "w"))
EOF

# Anchors first, all of them, against the files as they are now: fail loudly before any build.
python3 - "$scratch/mutants.json" "$src" "$filter" <<'EOF'
import json, sys, os
mutants, src, flt = json.load(open(sys.argv[1])), sys.argv[2], sys.argv[3]
bad = 0
for m in mutants:
    if flt and flt not in m["name"]: continue
    path = os.path.join(src, m["file"])
    n = open(path).read().count(m["old"]) if os.path.exists(path) else -1
    if n != 1:
        print("ANCHOR %s: %s in %s" % ("missing file" if n < 0 else "found %d times (need exactly 1)" % n, m["name"], m["file"]))
        bad += 1
sys.exit(1 if bad else 0)
EOF

nice -n 10 cmake -S "$src" -B "$build" -DCMAKE_BUILD_TYPE=Release -DCONFORMAL_POSE_BUILD_BENCHMARKS=OFF \
  >"$scratch/configure.log" 2>&1 || { tail -30 "$scratch/configure.log"; echo "configure failed"; exit 2; }

mapfile -t tests < <(python3 -c "
import json,sys
ms=json.load(open('$scratch/mutants.json')); seen=[]
for m in ms:
    if '$filter' and '$filter' not in m['name']: continue
    if m['test'] not in seen: seen.append(m['test'])
print('\n'.join(seen))")

build_test() { nice -n 10 cmake --build "$build" -j"$jobs" --target "$1" >"$scratch/build-$1.log" 2>&1; }
run_test() { (cd "$build/tests" && timeout 1200 "./$1" >"$scratch/run-$1.log" 2>&1); }

for t in "${tests[@]}"; do
  echo "baseline: building and running $t unmutated"
  build_test "$t" || { tail -40 "$scratch/build-$t.log"; echo "baseline build of $t failed"; exit 2; }
  run_test "$t" || { tail -40 "$scratch/run-$t.log"; echo "baseline: $t fails WITHOUT a mutant; fix that first"; exit 2; }
done

count=$(python3 -c "import json; print(len(json.load(open('$scratch/mutants.json'))))")
results=()
status=0
for ((i = 0; i < count; i++)); do
  IFS=$'\t' read -r name file test < <(python3 -c "
import json; m=json.load(open('$scratch/mutants.json'))[$i]; print(m['name']+'\t'+m['file']+'\t'+m['test'])")
  if [ -n "$filter" ] && [[ "$name" != *"$filter"* ]]; then continue; fi
  cp "$src/$file" "$pristine/file"
  python3 - "$scratch/mutants.json" "$i" "$src" <<'EOF'
import json, sys, os
m = json.load(open(sys.argv[1]))[int(sys.argv[2])]
path = os.path.join(sys.argv[3], m["file"])
s = open(path).read()
if s.count(m["old"]) != 1: sys.exit("anchor of %s not found exactly once in %s" % (m["name"], m["file"]))
open(path, "w").write(s.replace(m["old"], m["new"]))
EOF
  t0=$SECONDS
  if ! build_test "$test"; then
    verdict="ERROR (does not compile: see build-$test.log)"; status=1
  elif run_test "$test"; then
    verdict="SURVIVED"; status=1
  else
    verdict="killed"
  fi
  cp "$pristine/file" "$src/$file"
  touch "$src/$file"
  printf '  %-28s %-22s %s (%d s)\n' "$name" "$test" "$verdict" $((SECONDS - t0))
  results+=("$(printf '| %s | `%s` | `%s` | %s |' "$name" "$file" "$test" "$verdict")")
done

echo
echo "| mutant | file | test | result |"
echo "|---|---|---|---|"
printf '%s\n' "${results[@]}"
exit $status
