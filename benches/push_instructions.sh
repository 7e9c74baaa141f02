#!/usr/bin/env bash
# Instructions per streaming push on the host (x86-64), f64 and f32, counted by callgrind: the
# same 10,000 samples pushed once and twice, the difference over 10,000 (benches/push_instructions.rs).
#     bash benches/push_instructions.sh
set -euo pipefail
cd "$(dirname "$0")/.."
command -v valgrind >/dev/null || { echo "valgrind is needed (apt-get install valgrind)" >&2; exit 1; }
cargo build -q --release -p magcal-bench --bin push-instructions
bin=target/release/push-instructions
refs() {
  valgrind --tool=callgrind --callgrind-out-file=/dev/null "$bin" "$1" "$2" 2>&1 \
    | sed -n 's/.*refs: *//p' | tr -d ,
}
for kind in f64 f32; do
  one=$(refs "$kind" 1)
  two=$(refs "$kind" 2)
  echo "$kind push: $(( (two - one) / 10000 )) instructions per sample ($one and $two for one and two rounds of 10,000)"
done
