# No OOD rejection.
name: none
