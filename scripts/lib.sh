# Shared helpers for the scripts in this folder (sourced, not run).
CW_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
CW_BUILD="${CW_BUILD_DIR:-$CW_ROOT/build}"

# packages_in SECTION...: the package names listed under those sections of scripts/packages.txt
packages_in() {
  awk -v want=" $* " '
    /^[[:space:]]*#/ || /^[[:space:]]*$/ { next }
    /^\[/ { gsub(/[\[\]]/, ""); section = $0; next }
    index(want, " " section " ") { print $1 }
  ' "$CW_ROOT/scripts/packages.txt"
}

cw_jobs() { nproc 2>/dev/null || echo 2; }
