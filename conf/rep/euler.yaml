# Euler angles (radians); lowercase axes are extrinsic, uppercase intrinsic (scipy naming).
name: euler
convention: ZYX
