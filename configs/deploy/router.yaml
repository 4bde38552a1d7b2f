# asv router for a fleet across machines (asv router --config /etc/asv/router.yaml).  docs/fleet.md.
# Safe by default: TLS only, every session authenticated (user/password), zenoh access control for the whole
# fleet generated from the roles file (companion/security.py fleet_access_control):
#   /etc/asv/users.txt (mode 600):  alice:<password>   asv1:<password>   asv2:<password> ...
#   /etc/asv/roles.yaml:            {users: {alice: operator, ops-viewer: viewer, asv1: vehicle, asv2: vehicle}}
#   a vehicle's user is its vehicle id: it may publish and offer only under asv/<its id>/**
# Each vehicle's companion (configs/deploy/companion-fleet.yaml) is a client of this router and logs in with
# its own credentials file.  Routers on other machines: add them to router.connect (they need the same files).
# Relative paths are taken from this file's folder.
router:
  listen: ["tls/0.0.0.0:7446"]
  connect: []
  multicast_scouting: false
security:
  users_file: users.txt
  roles_file: roles.yaml
  tls_certificate: tls/router.crt
  tls_private_key: tls/router.key
  tls_root_ca_certificate: tls/ca.crt
