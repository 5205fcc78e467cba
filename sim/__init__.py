"""Software in the loop: JSBSim aircraft under our tracking autopilot behind MAVLink endpoints,
the lockstep fleet, flight logs, reports and the airframe envelope."""
