#!/usr/bin/env bash
# Download one TUM monoVO sequence into datasets/tum_mono/sequence_NN (images.zip stays zipped:
# lsdflow reads it as it is).
# Usage: datasets/fetch_tum_mono.sh 1         (1 .. 50; then: lsdflow run datasets/tum_mono/sequence_01 --out out)
# TUM_MONO_URL=<url of the sequence's .zip> overrides the address.
# Data: Engel, Usenko, Cremers, arXiv:1607.02555, TU Munich (see datasets/README.md).
set -euo pipefail
n="${1:?usage: $0 N   (N = 1 .. 50)}"
case "$n" in ''|*[!0-9]*) echo "the sequence number must be 1 .. 50, got '$n'" >&2; exit 2;; esac
n=$((10#$n))
if [ "$n" -lt 1 ] || [ "$n" -gt 50 ]; then echo "the sequence number must be 1 .. 50, got $n" >&2; exit 2; fi
name="$(printf 'sequence_%02d' "$n")"
url="${TUM_MONO_URL:-https://cvg.cit.tum.de/mono/dataset/$name.zip}"
dest="$(cd "$(dirname "$0")" && pwd)/tum_mono"
mkdir -p "$dest"
if [ -d "$dest/$name" ]; then echo "$dest/$name exists"; exit 0; fi
tmp="$(mktemp -d "$dest/.fetch.XXXXXX")"
trap 'rm -rf "$tmp"' EXIT
echo "downloading $url" >&2
curl -fL --progress-bar -o "$tmp/seq.zip" "$url"
unzip -q "$tmp/seq.zip" -d "$tmp"
if [ ! -f "$tmp/$name/times.txt" ]; then
  echo "the archive has no $name/times.txt (not a TUM monoVO sequence)" >&2; exit 1
fi
mv "$tmp/$name" "$dest/$name"
echo "$dest/$name"
