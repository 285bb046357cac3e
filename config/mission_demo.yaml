# A swarm that a mission flies (blf-run --mission examples/mission_demo.yaml): three
# quadcopters at rest on the ground plane z = 0 in a triangle about the origin (offsets 1 m
# from the centre), on the path topology, in the robust form with the gains of
# s1_distributed_robust.yaml. The trajectory is the plan's version 0: the centre at rest at
# the origin; the mission's commands change it from their times on (blf_core/model/plan.py).
name: mission_demo
mode: distributed
dt: 0.01
horizon: 50.0
ground: {height: 0.0}  # the plant's ground plane: rest before take-off and after landing
topology: topology_path3.yaml
trajectory:
  path: {x: {offset: 0.0}, y: {offset: 0.0}, z: {offset: 0.0}}
  offsets: [[1.0, 0.0, 0.0], [-0.5, 0.8660254037844386, 0.0], [-0.5, -0.8660254037844386, 0.0]]
  yaw: 0.1
initial:
  X1: [0.0, 0.0, 0.0]
  X2: [0.0, 0.0, 0.0]
  X3: [1.0, 0.0, -0.5, 0.8660254037844386, -0.5, -0.8660254037844386]
  X4: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  x5: [0.0, 0.0, 0.1]
  x6: [0.0, 0.0, 0.0]
control:
  form: robust
gains:
  kb1: 10.0
  ke1: 1.0
  kb3: 12.0
  ke3: 0.14
  kb5: 0.470931
  k1: 4.0848e-06
  k2: 0.837606
  k3: 0.00990039
  k4: 1.79736
  k5: 20.1675
  k6: 3.66137
