#!/usr/bin/env bash
# Fuzzes every decoder and parser for SECONDS each (default 180) with cargo-fuzz
# (libFuzzer), starting from and adding to the corpus kept in fuzz/corpus/<target>.
# Installs cargo-fuzz when missing. Stable toolchains need RUSTC_BOOTSTRAP=1 for the
# sanitizer flags cargo-fuzz passes; it is set here.
set -euo pipefail
cd "$(dirname "$0")"
seconds="${1:-180}"
command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --locked
export RUSTC_BOOTSTRAP=1
for t in wire scenario roster; do
  mkdir -p "corpus/$t"
  # Seeds: the shipped files for the parsers.
  case "$t" in
    scenario) cp ../deploy/scenarios/*.toml "corpus/$t/" ;;
  esac
  echo "== $t: ${seconds} s"
  cargo fuzz run "$t" "corpus/$t" -- -max_total_time="$seconds" -max_len=65536
done
