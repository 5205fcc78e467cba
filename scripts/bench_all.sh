#!/usr/bin/env bash
# Every benchmark, one after the other (they time themselves: do not run them side by side),
# writing tables on stdout and JSON/PNG under out/bench/. About 10 minutes on 2 cores.
set -euo pipefail
cd "$(dirname "$0")/.."
RZ=${RZ:-rendezvous}
out=${1:-out/bench}
mkdir -p "$out"
$RZ bench assign --out "$out/assign"
$RZ bench plan --nlp --repeats 3 --out "$out/plan"   # --nlp needs the bench extra (casadi)
$RZ bench export
$RZ bench upload --out "$out/upload"
$RZ bench sitl --out "$out/sitl"
$RZ bench envelope --out "$out/envelope"
$RZ bench fly --out "$out/fly"
$RZ bench airframe --out "$out/airframe"
$RZ bench replan --out "$out/replan"
$RZ bench suite --cases 100 --nlp --nlp-max-n 5 --out "$out/suite"   # --nlp needs the bench extra
$RZ bench campaign --out "$out/campaign"
# with an ArduPlane SITL build: RENDEZVOUS_ARDUPLANE=/path/to/arduplane $RZ bench arduplane --out "$out/arduplane"
