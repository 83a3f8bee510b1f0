#!/usr/bin/env bash
# Print the path of a working CPython X.Y (the first found), or nothing: `tools/find_python.sh 3.13`.
# Looks at pythonX.Y on PATH (a pyenv shim there may not run), then pyenv's installed versions,
# then the usual system places. The Makefile calls it; it never installs anything.
set -u
want="$1"
candidates=("python$want")
if command -v pyenv >/dev/null 2>&1; then
  root="$(pyenv root 2>/dev/null || true)"
  for dir in "$root"/versions/"$want" "$root"/versions/"$want".*; do
    candidates+=("$dir/bin/python$want")
  done
fi
candidates+=("/usr/local/bin/python$want" "/usr/bin/python$want" "/opt/homebrew/bin/python$want")
for candidate in "${candidates[@]}"; do
  path="$(command -v "$candidate" 2>/dev/null)" || continue
  if "$path" -c "import sys; sys.exit(sys.version_info[:2] != tuple(map(int, '$want'.split('.'))))" 2>/dev/null; then
    "$path" -c 'import sys; print(sys.executable)'
    exit 0
  fi
done
exit 0
