"""The paper's objects, in numpy: the graph, the desired trajectories, the links, the quadcopter.

graph       topology: validation, Laplacian L, neighbour sets, eig(L), connected components
trajectory  the shared path and the formation offsets (eqs. 50, 51; the general YAML form)
plan        the shared reference as a versioned plan a mission changes (joins continuous to the snap)
links       link models: delay distributions, Bernoulli and Gilbert-Elliott losses, seeded
dynamics    eqs. (6)-(8): Plant (fixed-step RK4 on the compiled kernel, rotors clipped), the
            mixer, rotor limits, the state check

May import errors, params and kernels; nothing above (scenario, control, protocol, record,
engine, tools, studies).
"""
