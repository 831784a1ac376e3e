# No food: the arm, the spoon and the bowl alone. For measuring the executor's own deadlines on a
# world whose physics keeps up with the wall clock on any machine (imrl-profile --food none).
name: none
food_type: none
property: granular
color_rgba: [0.0, 0.0, 0.0, 0.0]
particle_radius_m: 0.005
empty: true
