# One crossing of the Earth limb by a horizon crossing indicator (HCI) boresight.
# header.stamp: GPS time of the crossing. header.frame_id: "body".
std_msgs/Header header
uint8 sensor_id
uint8 EDGE_SPACE_TO_EARTH = 0         # boresight enters the Earth disc
uint8 EDGE_EARTH_TO_SPACE = 1         # boresight leaves the Earth disc
uint8 edge
float64[3] boresight_body             # unit boresight of the sensor in frame "body"
float64 timing_sigma_s                # 1-sigma timing noise of the crossing time, s
