# Health and solver timing of one controller.

std_msgs/Header header
string controller_id
# assignment generation the controller currently acts under
uint64 generation
uint32[] agents
# true once the solver is built and warm
bool ready
# solve times over a sliding window, s
float64 solve_time_median
float64 solve_time_p95
float64 solve_time_max
# counters since start
uint64 solves
uint64 deadline_misses
uint64 fallbacks
uint64 rejected_inputs
# true while the agents made no progress towards their references for a window (a jam)
bool stalled
# seconds since the distance still to go last shrank (0 when every agent has arrived)
float64 no_progress_seconds
