# A UR e-Series robot over RTDE (imrl_ctrl/backends/rtde.py, ur_rtde 1.6.5). CLI flags override these.
host: 127.0.0.1            # the controller; imrl-ursim listens on 127.0.0.K
servo_hz: 500              # e-Series streams servoJ at 500 Hz (CB3: 125)
# servoJ smoothing: the shortest lookahead and the highest gain ur_rtde accepts, so the controller
# adds as little lag as it can to setpoints the safety layer already time-parameterized
lookahead_s: 0.03
gain: 2000
start_tolerance_rad: 0.05  # refuse to start farther than this from the start pose (--move-home goes there)
# ur_rtde's setWatchdog: the robot stops its control script by itself when our inputs stop for
# longer than 1/watchdog_hz (100 ms: 50 servo periods, the late-tick fault count), so a dead or hung
# process stops the arm (20 ms tripped on this shared 2-core VM when the emulator was starved)
watchdog_hz: 10
# ur_rtde sees a closed socket at once (End of file) but a silent link only late, and then
# reconnects on its own; a robot whose state stops advancing for this long (25 periods) is a lost
# connection: the backend faults, the layer stops (30 ms tripped once on this loaded 2-core VM)
state_timeout_s: 0.05
# connect and protective-stop recovery wait this long for our receive stream to show the script
# playing (it lags the control interface's own by a packet or more under load), then refuse
ready_timeout_s: 2.0
# a learned policy's frames: none, or ursim (imrl-ursim's frame port on host; a RealSense source
# would be a third kind, see imrl_ctrl/camera.py); a frame older than max_frame_age_s stops the run
camera: none
camera_port: 30040
max_frame_age_s: 0.3
