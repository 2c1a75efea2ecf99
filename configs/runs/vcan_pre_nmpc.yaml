# Run file: the traction demo against whatever sends the sensor frames on vcan0.
scenario: mu_step
controller: pre_nmpc
lockstep: true
bus: {interface: socketcan, channel: vcan0, bitrate: 500000}
rerun: save
