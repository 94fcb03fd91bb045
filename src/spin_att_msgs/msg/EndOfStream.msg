# Sent by a node when its input stream has ended, so the next node can finish and flush.
# counts[i] messages were published on topics[i] before this marker.
std_msgs/Header header
string node
string[] topics
uint64[] counts
