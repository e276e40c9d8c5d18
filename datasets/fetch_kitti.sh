#!/usr/bin/env bash
# Download KITTI odometry sequence XX into datasets/kitti/sequences/XX and its poses into
# datasets/kitti/poses/ (ground truth exists for 00 .. 10).
# Usage: datasets/fetch_kitti.sh 00 [gray|color]
#   then: lsdflow run datasets/kitti/sequences/00 --groundtruth datasets/kitti/poses/00.txt --out out
# KITTI publishes the images only as one archive of all 22 sequences (gray 22 GB, color 65 GB);
# it is downloaded once into datasets/kitti/ (kept for the next sequence; delete it when done)
# and only the sequence asked for is unpacked. KITTI_URL=<base url> overrides the address.
# Data: Geiger, Lenz, Urtasun, CVPR 2012, CC BY-NC-SA 3.0 (see datasets/README.md).
set -euo pipefail
seq="${1:?usage: $0 00 [gray|color]   (00 .. 21)}"
kind="${2:-gray}"
case "$seq" in [0-2][0-9]) ;; *) echo "the sequence must be two digits 00 .. 21, got '$seq'" >&2; exit 2;; esac
if [ "$((10#$seq))" -gt 21 ]; then echo "the sequence must be 00 .. 21, got '$seq'" >&2; exit 2; fi
case "$kind" in gray|color) ;; *) echo "the image kind must be gray or color, got '$kind'" >&2; exit 2;; esac
base="${KITTI_URL:-https://s3.eu-central-1.amazonaws.com/avg-kitti}"
dest="$(cd "$(dirname "$0")" && pwd)/kitti"
mkdir -p "$dest/sequences" "$dest/poses"
tmp=""
trap 'if [ -n "$tmp" ]; then rm -rf "$tmp"; fi' EXIT
fetch() {  # fetch <archive>: download into $dest unless complete already
  if [ -f "$dest/$1" ]; then return; fi
  echo "downloading $base/$1" >&2
  curl -fL --progress-bar -o "$dest/.$1.part" "$base/$1"
  mv "$dest/.$1.part" "$dest/$1"
}
fetch data_odometry_poses.zip
if [ ! -f "$dest/poses/00.txt" ]; then
  tmp="$(mktemp -d "$dest/.fetch.XXXXXX")"
  unzip -q "$dest/data_odometry_poses.zip" -d "$tmp"
  mv "$tmp"/dataset/poses/*.txt "$dest/poses/"
  rm -rf "$tmp"; tmp=""
fi
if [ -d "$dest/sequences/$seq" ]; then echo "$dest/sequences/$seq exists"; exit 0; fi
fetch "data_odometry_$kind.zip"
tmp="$(mktemp -d "$dest/.fetch.XXXXXX")"
unzip -q "$dest/data_odometry_$kind.zip" "dataset/sequences/$seq/*" -d "$tmp"
mv "$tmp/dataset/sequences/$seq" "$dest/sequences/$seq"
echo "$dest/sequences/$seq"
