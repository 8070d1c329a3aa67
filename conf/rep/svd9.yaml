# SVD special orthogonalisation of a 3x3 output (Levinson et al. 2020).
name: svd9
