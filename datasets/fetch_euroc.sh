#!/usr/bin/env bash
# Download one EuRoC MAV sequence (ASL folder form) into datasets/euroc/<name>.
# Usage: datasets/fetch_euroc.sh V1_01_easy   (then: lsdflow run datasets/euroc/V1_01_easy --out out)
# Names: MH_01_easy MH_02_easy MH_03_medium MH_04_difficult MH_05_difficult
#        V1_01_easy V1_02_medium V1_03_difficult V2_01_easy V2_02_medium V2_03_difficult
# EUROC_URL=<url of the sequence's .zip> overrides the address (the original ETH server may not answer).
# Data: Burri et al., IJRR 2016, ASL ETH Zurich (see datasets/README.md).
set -euo pipefail
name="${1:?usage: $0 V1_01_easy | MH_01_easy | ... (see the header of this script)}"
case "$name" in
  MH_0[1-5]_*) room=machine_hall;;
  V1_0[1-3]_*) room=vicon_room1;;
  V2_0[1-3]_*) room=vicon_room2;;
  *) echo "unknown EuRoC sequence '$name' (MH_01_easy .. MH_05_difficult, V1_01_easy .. V2_03_difficult)" >&2; exit 2;;
esac
url="${EUROC_URL:-http://robotics.ethz.ch/~asl-datasets/ijrr_euroc_mav_dataset/$room/$name/$name.zip}"
dest="$(cd "$(dirname "$0")" && pwd)/euroc"
mkdir -p "$dest"
if [ -d "$dest/$name" ]; then echo "$dest/$name exists"; exit 0; fi
tmp="$(mktemp -d "$dest/.fetch.XXXXXX")"
trap 'rm -rf "$tmp"' EXIT
echo "downloading $url" >&2
curl -fL --progress-bar -o "$tmp/seq.zip" "$url"
mkdir "$tmp/$name"
unzip -q "$tmp/seq.zip" -d "$tmp/$name"
if [ ! -f "$tmp/$name/mav0/cam0/data.csv" ]; then
  echo "the archive has no mav0/cam0/data.csv (not a EuRoC sequence in ASL form)" >&2; exit 1
fi
rm -rf "$tmp/$name/__MACOSX"
mv "$tmp/$name" "$dest/$name"
echo "$dest/$name"
