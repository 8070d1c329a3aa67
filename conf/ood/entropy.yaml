# The differential entropy of the Bingham belief of A as the OOD score (rep=A).
name: entropy
q: 0.75
