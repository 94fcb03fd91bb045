# replay's announcement of the messages it publishes next, in the bag's order (one per batch of
# messages, before them): the i-th is on topics[i], at bag log time log_time_ns[i] (ROS time:
# int ns since 1970-01-01 UTC).
string[] topics
int64[] log_time_ns
