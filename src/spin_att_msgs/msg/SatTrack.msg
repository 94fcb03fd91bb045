# Smoothed tracking result for one burst, one antenna and one PRN (or the truth of the same fields).
# header.stamp: GPS time of the burst's first sample. header.frame_id: antenna id.
# Sign conventions: carrier_phase_cycles is the received carrier phase relative to the nominal IF,
# phi(t) = -range(t)/lambda + clock terms + constants, so doppler_hz = d(phi)/dt (positive when approaching).
# code_phase_chips is the received C/A code phase (0..1023) at each time.
std_msgs/Header header
uint32 burst_index
string antenna_id
uint8 prn
uint8 STATUS_TRACKED = 0
uint8 STATUS_WEAK = 1                 # acquired but below the detection threshold; histories may be empty
uint8 STATUS_NOT_DETECTED = 2         # searched, nothing found
uint8 STATUS_BAD_INPUT = 3            # burst unusable (short, NaN, saturated, unknown encoding, antenna missing)
uint8 STATUS_FAILED = 4               # tracking diverged
uint8 status
string status_reason                  # human-readable reason when status != TRACKED
float64 cn0_dbhz                      # estimated carrier-to-noise density, dB-Hz
float64[] t_rel_s                     # sample times relative to header.stamp, s
float64[] carrier_phase_cycles
float64[] carrier_phase_sigma_cycles
float64[] doppler_hz
float64[] doppler_sigma_hz
float64[] doppler_rate_hz_s
float64[] doppler_rate_sigma_hz_s
float64[] code_phase_chips
float64[] code_phase_sigma_chips
float64[] amplitude                   # correlation amplitude, units of the accumulator output
float64[] amplitude_sigma
int8[] data_bits                      # data-bit decision (+1/-1) at each sample time
