# 6D: two columns orthonormalised by Gram-Schmidt (Zhou et al. 2019).
name: 6D
