# Negative log-likelihood of the target under the Bingham belief of A (rep=A); mix in the chordal
# point loss with chordal_weight > 0.
name: bingham
chordal_weight: 0.0
