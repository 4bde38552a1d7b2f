# asv router: a zenoh router for a fleet on one machine (asv router --config FILE; asv fleet starts one).
# Companions are its clients:  zenoh: {mode: client, listen: [], connect: ["tcp/127.0.0.1:7446"]}
# Operators connect here too:  asv op --connect tcp/127.0.0.1:7446 fleet
# Loopback and no authentication: only this machine's processes.  Across machines: configs/deploy/router.yaml.
router:
  listen: ["tcp/127.0.0.1:7446"]
  connect: []                 # other routers
  multicast_scouting: false
