# The companion of one vehicle of a fleet, a client of asv router (configs/deploy/router.yaml):
#   asv companion --config /etc/asv/companion-fleet.yaml
# It does not listen itself: every operator reaches it through the router, which authenticates them and keeps
# each to her own keys; the companion logs into the router with its own credentials (user = its vehicle id,
# role "vehicle" in the router's roles file) and checks every verb against the sender's role (roles.yaml, the
# router's file).  Relative paths are taken from this file's folder.
companion:
  vehicle_id: asv1
  run_dir: /var/lib/asv/runs
bridge:
  autopilot_url: "udpin://:14540"
  autopilot_sysid: 1
  signing:
    enabled: true
    key_file: mavlink.key
    timestamp_file: signing_timestamp
zenoh:
  mode: client
  listen: []
  connect: ["tls/router.plant.local:7446"]
security:
  credentials_file: asv1.credentials    # asv1:<password>, mode 600 (the router's users.txt has the same line)
  roles_file: roles.yaml                # the router's roles: who may do what on this vehicle
  tls_certificate: tls/vehicle.crt
  tls_private_key: tls/vehicle.key
  tls_root_ca_certificate: tls/ca.crt
