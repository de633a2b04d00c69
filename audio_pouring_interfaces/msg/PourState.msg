# pour_controller_node's state as `pour_state` says it, typed, with its numbers.
# Published on `pour_status` at each change (reliable, transient local).
builtin_interfaces/Time stamp  # when the state began
string state                   # IDLE, POURING, STOPPING, RETURNING, DONE or ABORTED
string reason                  # why it aborted; '' otherwise
float64 target_air_column      # m: the pour's target
float64 air_column             # m: the last reading then (NaN: none)
