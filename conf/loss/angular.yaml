# Squared geodesic angle (radians).
name: angular
