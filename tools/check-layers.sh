#!/usr/bin/env bash
# The layering of docs/design.md section 7, checked on the include lines: a header under
# include/conformal_pose/ may include its own layer and the layers below, never above; pnp/ and
# ift/ never include each other; the core includes nothing outside Eigen and the standard library;
# applications (examples/, fuzz/, python/) never name a detail:: namespace (the library's, or one of their
# own that would hide a call to it: theirs is called impl). Prints every violation; exit 1 if any.
set -euo pipefail
cd "$(dirname "$0")/.."
declare -A layer=(
  [core]=1 [rotation]=1 [camera]=1
  [keypoints]=2 [scores]=2 [calibration]=2
  [objective]=3
  [pnp]=4 [ift]=4
  [propagation]=5 [metrics]=5
  [pipeline]=6 [testing]=6 [visualization]=6
  [baselines]=7 [evaluation]=7
)
bad=0
for f in include/conformal_pose/*/*.hpp include/conformal_pose/*/detail/*.hpp; do
  [ -f "$f" ] || continue
  from=${f#include/conformal_pose/}; from=${from%%/*}  # a layer's detail/ files are in its layer
  [ -n "${layer[$from]:-}" ] || { echo "$f: folder '$from' has no layer in tools/check-layers.sh"; bad=1; continue; }
  while IFS= read -r inc; do
    to=${inc#conformal_pose/}; to=${to%%/*}
    [ -n "${layer[$to]:-}" ] || { echo "$f: includes $inc, whose folder has no layer"; bad=1; continue; }
    if [ "${layer[$to]}" -gt "${layer[$from]}" ]; then
      echo "$f (layer ${layer[$from]}) includes $inc (layer ${layer[$to]}): upward"; bad=1
    fi
    if { [ "$from" = pnp ] && [ "$to" = ift ]; } || { [ "$from" = ift ] && [ "$to" = pnp ]; }; then
      echo "$f includes $inc: pnp/ and ift/ must not include each other"; bad=1
    fi
  done < <(sed -n 's/^#include "\(conformal_pose\/[^"]*\)".*/\1/p' "$f")
  if grep -nE '^#include <' "$f" | grep -vE '<(Eigen|unsupported/Eigen)/|<[a-z_]+>' | grep -q .; then
    if [ "${layer[$from]}" -lt 7 ]; then
      echo "$f: the core includes something other than Eigen and the standard library:"; grep -nE '^#include <' "$f" | grep -vE '<(Eigen|unsupported/Eigen)/|<[a-z_]+>'; bad=1
    fi
  fi
done
for d in examples fuzz python; do
  [ -d "$d" ] || continue
  if grep -rnE '\bdetail::' "$d" --include='*.cpp' --include='*.hpp' --include='*.h' --include='*.cc'; then
    echo "applications call detail:: above (add a public helper instead)"; bad=1
  fi
done
if [ "$bad" -eq 0 ]; then echo "layers: every include goes down or sideways; no detail:: in applications"; fi
exit "$bad"
