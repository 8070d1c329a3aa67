# Squared chordal distance |R - R_gt|_F^2 (all experiments of the paper).
name: chordal
