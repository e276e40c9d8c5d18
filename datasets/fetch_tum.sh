#!/usr/bin/env bash
# Download one TUM RGB-D sequence into datasets/tum/<name>.
# Usage: datasets/fetch_tum.sh fr1/xyz        (then: lsdflow run datasets/tum/rgbd_dataset_freiburg1_xyz --camera tum1 --out out)
# Data: CC BY 4.0, Sturm et al., IROS 2012, TU Munich (see datasets/README.md).
set -euo pipefail
seq="${1:?usage: $0 fr1/xyz | fr2/desk | fr3/long_office_household | ...}"
fr="${seq%%/*}"; name="${seq#*/}"
case "$fr" in fr1) n=1;; fr2) n=2;; fr3) n=3;; *) echo "unknown camera '$fr' (fr1, fr2, fr3)" >&2; exit 2;; esac
base="rgbd_dataset_freiburg${n}_${name//\//_}"
url="https://cvg.cit.tum.de/rgbd/dataset/freiburg${n}/${base}.tgz"
dest="$(cd "$(dirname "$0")" && pwd)/tum"
mkdir -p "$dest"
if [ -d "$dest/$base" ]; then echo "$dest/$base exists"; exit 0; fi
tmp="$(mktemp -d "$dest/.fetch.XXXXXX")"
trap 'rm -rf "$tmp"' EXIT
echo "downloading $url" >&2
curl -fL --progress-bar -o "$tmp/seq.tgz" "$url"
tar -xzf "$tmp/seq.tgz" -C "$tmp"
mv "$tmp/$base" "$dest/$base"
echo "$dest/$base"
