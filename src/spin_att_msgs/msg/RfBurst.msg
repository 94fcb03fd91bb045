# One burst of raw RF front-end samples from every antenna, all on the common clock.
# header.stamp: GPS time (seconds since 1980-01-06T00:00:00, no leap seconds) of the first sample.
# header.frame_id: "body".
std_msgs/Header header
uint32 burst_index                   # 0-based burst counter in the recording
float64 eci_epoch_gps_s              # GPS time at which frame "eci" coincides with WGS-84 ECEF, s
float64 sample_rate_hz               # front-end sample rate, Hz
float64 center_frequency_hz          # RF carrier the front-end is tuned to (L1 = 1575.42e6), Hz
float64 if_frequency_hz              # intermediate frequency of the carrier in the samples, Hz (0 for zero-IF complex)
uint8 ENCODING_REAL = 0              # one int8 per sample
uint8 ENCODING_COMPLEX = 1           # interleaved int8 I, Q per sample
uint8 encoding                       # ENCODING_REAL or ENCODING_COMPLEX
uint8 bits_per_sample                # quantizer bits per real component (2 = values in {-3,-1,1,3})
string[] antenna_ids                 # e.g. ["A", "B"]
float64[] antenna_positions_body_m   # 3 per antenna (x, y, z) in frame "body", m, same order as antenna_ids
uint32 samples_per_antenna           # complex or real samples per antenna
int8[] samples                       # antenna-major: antenna 0's samples, then antenna 1's, ...
