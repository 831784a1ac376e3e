"""MuJoCo simulation of the UR3e scooping scene (bowls, food particles, spoon)."""
