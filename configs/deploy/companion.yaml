# The companion as deployed on a vehicle's companion computer, on top of the shipped companion.yaml:
#   asv companion --config /etc/asv/companion.yaml
# Safe by default: MAVLink 2 signing on the autopilot link, zenoh open to the network only over TLS and only
# to authenticated users with roles.  Before the first start (docs/deploy.md):
#   asv keys new /etc/asv/mavlink.key                  # the signing key (mode 600); give PX4 the same key
#   printf 'alice:%s\n' "$(openssl rand -hex 16)" > /etc/asv/users.txt && chmod 600 /etc/asv/users.txt
#   /etc/asv/roles.yaml: {users: {alice: operator, ops-viewer: viewer}}
#   /etc/asv/tls/: this vehicle's certificate, its private key (mode 600) and the fleet's root CA
# Relative paths are taken from this file's folder.
companion:
  vehicle_id: asv1
  run_dir: /var/lib/asv/runs
bridge:
  autopilot_url: "udpin://:14540"        # PX4's companion link (MAV_1_CONFIG, port 14540)
  autopilot_sysid: 1                     # the link locks onto this autopilot; other senders are counted, never answered
  signing:
    enabled: true
    key_file: mavlink.key
    timestamp_file: signing_timestamp
zenoh:
  listen: ["tls/0.0.0.0:7447"]
security:
  users_file: users.txt
  roles_file: roles.yaml
  tls_certificate: tls/vehicle.crt
  tls_private_key: tls/vehicle.key
  tls_root_ca_certificate: tls/ca.crt
