#!/usr/bin/env bash
# Regenerate every report in reports/ from the studies (run from the repository root, with the
# package installed). Nothing in reports/ is edited by hand. The runs start over (--restart): a
# run resumed from an older runs/ folder would mix its numbers with the new code's; a report's
# folder is emptied first, so that no figure of an older layout stays behind.
set -euo pipefail
python benchmarks/convergence.py                      # reports/convergence.md
python benchmarks/p1p2_definition.py                  # reports/p1p2_definition.md, p1p2_sensitivity.md (about 3 minutes)
python benchmarks/validation.py                       # reports/validation.md (about 1.5 minutes)
vict-mc figures studies/zhai1997 --out reports/zhai1997 --restart
vict-mc run studies/mc_random_track.toml --out runs/mc_random_track --quiet --restart
rm -rf reports/mc_random_track && vict-mc report runs/mc_random_track --out reports/mc_random_track
vict-mc run studies/mc_p1p2_risk.toml --out runs/mc_p1p2_risk --quiet --restart
rm -rf reports/mc_p1p2_risk && vict-mc report runs/mc_p1p2_risk --out reports/mc_p1p2_risk
vict-mc run studies/mc_sobol.toml --out runs/mc_sobol --quiet --restart
rm -rf reports/mc_sobol && vict-mc report runs/mc_sobol --out reports/mc_sobol
vict-mc run studies/track_quality.toml --out runs/track_quality --quiet --restart
rm -rf reports/track_quality && vict-mc report runs/track_quality --out reports/track_quality
vict-mc run studies/train_sleepers.toml --out runs/train_sleepers --quiet --restart
rm -rf reports/train_sleepers && vict-mc report runs/train_sleepers --out reports/train_sleepers
vict-mc run studies/reliability_p2.toml --out runs/reliability_p2 --quiet --restart
rm -rf reports/reliability_p2 && vict-mc report runs/reliability_p2 --out reports/reliability_p2
vict-mc run studies/reliability_p2_fragility.toml --out runs/reliability_p2_fragility --quiet --restart
rm -rf reports/reliability_p2_fragility && vict-mc report runs/reliability_p2_fragility --out reports/reliability_p2_fragility
python benchmarks/fragility_check.py                  # reports/reliability_p2_fragility_check.md
python benchmarks/site_year_vict.py                   # reports/site_year_vict.md
python benchmarks/reliability_vict.py                 # reports/reliability_vict.md
python benchmarks/reliability_coverage.py             # reports/reliability_methods.md
python benchmarks/coverage.py                         # reports/coverage.md (about 45 minutes)
python benchmarks/mc_1024.py                          # reports/mc_benchmark.md
python benchmarks/scaling.py                          # reports/performance.md (tables)
