"""Software in the loop: JSBSim aircraft under our tracking autopilot behind MAVLink endpoints,
the lockstep fleet, closed-loop verification flights and their reports."""
