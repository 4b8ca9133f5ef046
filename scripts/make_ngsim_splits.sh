#!/usr/bin/env bash
# Cuts the real NGSIM recordings (../shared/data/ngsim, CommonRoad XML) into train / val / test by recording:
#
#   - each recording is imported once (`rewam import commonroad`, the default cut, or --stride S for a denser one);
#   - recordings that share recorded traffic are one group and go to one split together (scripts/ngsim_groups.py);
#   - per location (Lankershim, Peachtree, US-101) the groups that give scenes are dealt in a seeded order: 15% of
#     them (at least one) to test, 15% (at least one) to val, the rest to train, so every split holds every
#     location and several recordings;
#   - a scene that repeats an earlier one of its split (the same ego and agents: the recordings of a group repeat
#     the same traffic under other benchmark ids) is kept once;
#   - writes OUT/{train,val,test}.jsonl, OUT/splits.tsv (recording, location, group, scenes, split) and
#     OUT/splits.log: the counts per split x location and the interaction-group shares of every split.
#
#   scripts/make_ngsim_splits.sh                    from ../shared/data/ngsim into out/ngsim (seed 22)
#   scripts/make_ngsim_splits.sh --stride 0.5       a denser cut (more, overlapping scenes; for training)
#   NGSIM=dir OUT=dir SEED=n REWAM=path ...         other folders, seed or binary
#
# The split of a recording depends on the seed and the recordings only, never on the stride: a denser training cut
# keeps every recording in the split it has at the default cut. The test split is for measuring, never for tuning.
# The outputs are large and not committed; data/ngsim-splits.tsv records the assignment the default run makes.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
rewam="${REWAM:-$here/build/bindings_cli/rewam}"
ngsim="${NGSIM:-$here/../shared/data/ngsim}"
out="${OUT:-$here/out/ngsim}"
seed="${SEED:-22}"
stride=""
while (($#)); do
  case "$1" in
    --stride) stride="${2:?--stride needs seconds}"; shift 2 ;;
    *) echo "make_ngsim_splits: unknown argument '$1' (see the header of $0)" >&2; exit 2 ;;
  esac
done
if [[ ! -d "$ngsim" ]] || ! compgen -G "$ngsim/*.xml" > /dev/null; then
  echo "make_ngsim_splits: no NGSIM recordings at $ngsim (the folder is absent or has no .xml):" \
       "the real splits cannot be made here; set NGSIM=dir to point at the recordings" >&2
  exit 1
fi
[[ -x "$rewam" ]] || { echo "make_ngsim_splits: no rewam binary at $rewam (build first, or set REWAM)" >&2; exit 1; }
mkdir -p "$out/recordings"
log="$out/splits.log"
: > "$log"

echo "make_ngsim_splits: grouping the recordings of $ngsim" | tee -a "$log"
python3 "$here/scripts/ngsim_groups.py" groups "$ngsim" > "$out/groups.txt"

# The default cut decides the split (scene counts per group); a --stride cut is imported on top of it.
: > "$out/counts.txt"
while read -r file loc grp; do
  name="${file%.xml}"
  rec="$out/recordings/$name.jsonl"
  "$rewam" import commonroad "$ngsim/$file" -o "$rec" > /dev/null 2> "$out/recordings/$name.log" ||
    { cat "$out/recordings/$name.log" >&2; exit 1; }
  n=$(wc -l < "$rec")
  echo "$file $loc $grp $n" >> "$out/counts.txt"
done < "$out/groups.txt"
python3 "$here/scripts/ngsim_groups.py" assign "$out/counts.txt" "$seed" > "$out/assign.txt"
join <(sort "$out/counts.txt") <(sort "$out/assign.txt") |
  awk 'BEGIN { OFS = "\t"; print "recording", "location", "group", "scenes", "split" } { print $1, $2, $3, $4, $5 }' \
  > "$out/splits.tsv"

if [[ -n "$stride" ]]; then
  echo "make_ngsim_splits: re-importing every recording with --stride $stride" | tee -a "$log"
  while read -r file _; do
    name="${file%.xml}"
    "$rewam" import commonroad "$ngsim/$file" --stride "$stride" -o "$out/recordings/$name.jsonl" > /dev/null \
      2> "$out/recordings/$name.log" || { cat "$out/recordings/$name.log" >&2; exit 1; }
  done < "$out/groups.txt"
fi

for split in train val test; do
  : > "$out/$split.jsonl.tmp"
  awk -v s="$split" -F'\t' 'NR > 1 && $5 == s { print $1 }' "$out/splits.tsv" | while read -r file; do
    cat "$out/recordings/${file%.xml}.jsonl" >> "$out/$split.jsonl.tmp"
  done
  # The recordings of one group repeat the same traffic: each scene is kept once.
  python3 "$here/scripts/ngsim_groups.py" dedup "$out/$split.jsonl.tmp" "$out/$split.jsonl" | tee -a "$log"
  rm "$out/$split.jsonl.tmp"
done

{
  echo "seed $seed, stride ${stride:-default (2 s)}, recordings from $ngsim"
  echo
  echo "scenes per split and location (recordings in brackets; counts at the default cut):"
  awk -F'\t' 'NR > 1 { n[$5 FS $2] += $4; r[$5 FS $2]++; locs[$2] = 1 }
    END { printf "%-8s", "split"; for (l in locs) printf " %18s", l; print "";
          split("train val test", ss, " ");
          for (i = 1; i <= 3; i++) { printf "%-8s", ss[i];
            for (l in locs) printf " %11d (%3d)", n[ss[i] FS l], r[ss[i] FS l]; print "" } }' "$out/splits.tsv"
  echo
  echo "recordings that give no scene at the default cut, and why:"
  awk -F'\t' 'NR > 1 && $4 == 0 { print $1 }' "$out/splits.tsv" | while read -r file; do
    echo "  $file: $(grep -o '(no scene: .*)$' "$out/recordings/${file%.xml}.log" | sed 's/^(no scene: //; s/)$//' || echo '?')"
  done
  echo
  for split in train val test; do
    echo "$split: $("$rewam" info "$out/$split.jsonl" | grep -E '^(scenes|interaction groups|map repairs)' | tr '\n' ';')"
  done
} | tee -a "$log"
echo "make_ngsim_splits: wrote $out/{train,val,test}.jsonl, $out/splits.tsv, $log"
