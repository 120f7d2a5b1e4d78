#!/usr/bin/env bash
# Plots evaluated MPG per training cycle (the paper's Figure 3) from rpl train outputs.
#   scripts/plot_curves.sh OUT.png BASELINE_MPG LABEL=DIR [LABEL=DIR ...]
# Each DIR holds the curve.csv that `rpl train --out DIR` writes. Needs gnuplot.
# COLUMN=6 YLABEL='...' in the environment plots another column of curve.csv (6: the
# evaluation's mean reward per step) against the baseline's value given as BASELINE_MPG.
set -euo pipefail
if [ $# -lt 3 ]; then
  echo "usage: $0 OUT.png BASELINE_MPG LABEL=DIR [LABEL=DIR ...]" >&2
  exit 2
fi
out=$1 baseline=$2
# YRANGE=lo:hi in the environment fixes the y axis.
shift 2
command -v gnuplot >/dev/null || { echo "plot_curves: gnuplot is not installed (apt-get install gnuplot-nox)" >&2; exit 1; }
plots="${baseline} with lines dt 2 lw 2 lc rgb 'black' title 'baseline (source policy)'"
for spec in "$@"; do
  label=${spec%%=*} dir=${spec#*=}
  label=${label//\'/\'\'}  # a quote inside a gnuplot '...' string is doubled
  [ -f "$dir/curve.csv" ] || { echo "plot_curves: $dir/curve.csv not found" >&2; exit 2; }
  plots+=", '$dir/curve.csv' using 1:${COLUMN:-3} with linespoints pt 7 ps 0.5 lw 1.5 title '$label'"
done
gnuplot <<GP
set terminal pngcairo noenhanced size 900,500 font 'Sans,11'
set output '$out'
set datafile separator ','
set key bottom right
set grid
${YRANGE:+set yrange [$YRANGE]}
set xlabel 'training cycle (noisy FTP-75+HUDDS)'
set ylabel '${YLABEL:-evaluated MPG (noise-free FTP-75+HUDDS, mode action)}'
plot $plots
GP
echo "plot_curves: wrote $out"
