#!/usr/bin/env bash
# The repository stands alone: no file of it refers to the team's folder beside the checkout, which a
# user's clone does not have (the data it needs is in data/). CHANGELOG.md may name it as history.
# Prints each offending line; exit 1 if any. ctest runs it as `standalone`.
set -euo pipefail
cd "$(dirname "$0")/.."
# Spelled in two pieces so that this script does not match itself.
folder='shar''ed'
pattern="\.\./${folder}|${folder}/data"
if git rev-parse --is-inside-work-tree > /dev/null 2>&1; then
  files=$(git ls-files --cached --others --exclude-standard)
else
  files=$(find . -type f -not -path './.git/*' -not -path './build*' | sed 's|^\./||')
fi
hits=$(printf '%s\n' "$files" | grep -v -e '^CHANGELOG\.md$' | while IFS= read -r f; do
  [ -f "$f" ] && grep -nIE "$pattern" "$f" /dev/null || true
done)
if [ -n "$hits" ]; then
  printf '%s\n' "$hits"
  echo "standalone: the lines above refer to a folder outside the repository (read data/ instead)"
  exit 1
fi
echo "standalone: no file refers to a folder outside the repository"
