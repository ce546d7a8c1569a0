#!/usr/bin/env bash
# Checks that every C++ source of the project is formatted by .clang-format (clang-format 14,
# Debian's `clang-format`); exits 1 naming the files that are not. With --fix, formats them.
#   scripts/check-format.sh [--fix]
set -euo pipefail
cd "$(dirname "$0")/.."
mapfile -d '' files < <(find common client server solver tests bench \
    -type f \( -name '*.cpp' -o -name '*.hpp' -o -name '*.inc' -o -name '*.h' \) -print0 | sort -z)
if [[ ${1:-} == --fix ]]; then
  clang-format -i "${files[@]}"
  exit 0
fi
bad=()
for f in "${files[@]}"; do
  clang-format --dry-run --Werror "$f" >/dev/null 2>&1 || bad+=("$f")
done
if ((${#bad[@]} > 0)); then
  echo "check-format: ${#bad[@]} file(s) differ from .clang-format (scripts/check-format.sh --fix):" >&2
  printf '  %s\n' "${bad[@]}" >&2
  exit 1
fi
echo "check-format: ${#files[@]} files formatted"
