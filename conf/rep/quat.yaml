# Unit quaternion: a normalised 4-vector.
name: quat
