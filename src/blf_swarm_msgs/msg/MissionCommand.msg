# One mission command (blf_core/scenario/mission.py documents each): what every agent makes of
# the swarm's shared plan. Fields a command does not use stay empty or 0. Units: m, s, m/s.
string command        # takeoff, hover, go_to, follow, formation, land or emergency
float64 height        # takeoff: the centre's height; land: the agents' height (m)
float64 duration      # takeoff, hover, go_to, formation, land (s); 0: not given
float64 speed         # go_to: the peak speed (m/s); 0: not given (then duration)
float64[] centre      # go_to: [x, y, z] (m)
float64[] offsets     # formation: one [dx, dy, dz] row per agent, in the topology's order, flattened (m)
float64[] waypoints   # follow: rows [t, x, y, z] (t in s after the command's start), flattened
string path           # follow: a preset path (helix, s_shape), or empty
float64[] path_offset # follow, the path's axis form: offset of x, y, z (m) (3 values, or empty)
float64[] path_rate   # follow, the path's axis form: rate of x, y, z (m/s) (3 values, or empty)
float64[] path_sines  # follow, the path's axis form: rows [axis 0..2, amplitude, omega, phase], flattened
float64[] polynomial  # follow: rows of Crazyswarm's 33 columns (duration, x^0..x^7, y^.., z^.., yaw^..), flattened
float64 blend         # follow: the join's duration (s); 0: the default
bool relative         # follow: start the path where the centre is
