"""ducklane in gym-duckietown: evaluation, truth frames and the sign convention.

Modules:
  convention  the one conversion between the gym's lane pose and ducklane's (src/lane.rs)
  gymenv      creating a quiet, headless Simulator and placing the robot at a pose
  camera_model the gym's camera as ducklane configures it; the effective pitch (stdlib only)
  lanes       the map's lane curves, a lane graph, map analysis, start poses, the lane tracker
  pipe        a client of ducklane's pipe protocol v1 (`ducklane run --world pipe`)
  controllers ducklane over the pipe, and a privileged pure-pursuit baseline
  episode     one closed-loop episode: end rules and metrics
  report      the Figure-2 table and the JSON
"""
