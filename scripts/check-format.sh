#!/usr/bin/env bash
# Checks that every C++ file of the repository (tracked, and new files git does not ignore; in a
# copy without .git, every C++ file outside build*/) is formatted as .clang-format says:
# clang-format --dry-run --Werror on each. Lists the files that are not and exits 1; exits 0 when
# all are. Reformat a listed file with `clang-format -i FILE`.
#   scripts/check-format.sh            all C++ files
#   scripts/check-format.sh FILE...    only these
# CLANG_FORMAT selects the binary (default clang-format; Debian: clang-format).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
clang_format=${CLANG_FORMAT:-clang-format}
if ! command -v "$clang_format" > /dev/null; then
  echo "error: $clang_format not found (Debian: apt-get install clang-format)" >&2
  exit 2
fi

if (($#)); then
  files=("$@")
elif git rev-parse --is-inside-work-tree > /dev/null 2>&1; then
  mapfile -d '' files < <(git ls-files -z --cached --others --exclude-standard -- \
                            '*.cpp' '*.hpp' '*.h' '*.cc')
else  # a copy without .git (as CI makes): every C++ file outside build folders
  mapfile -d '' files < <(find . \( -path './build*' -o -path './.*' \) -prune -o -type f \
                            \( -name '*.cpp' -o -name '*.hpp' -o -name '*.h' -o -name '*.cc' \) \
                            -printf '%P\0' | sort -z)
fi

unformatted=()
checked=0
for f in "${files[@]}"; do
  [[ -f $f ]] || continue  # listed by git but deleted in the working tree
  checked=$((checked + 1))
  if ! "$clang_format" --dry-run --Werror "$f" > /dev/null 2>&1; then
    unformatted+=("$f")
  fi
done

if ((${#unformatted[@]})); then
  echo "not formatted as .clang-format says (${#unformatted[@]} of $checked files):" >&2
  printf '  %s\n' "${unformatted[@]}" >&2
  echo "reformat with: clang-format -i FILE" >&2
  exit 1
fi
echo "clang-format: all $checked files formatted"
