# The lab network's profile (docs/zenoh.md "Lab profile"): mutual TLS, user/password and Zenoh's
# access control with default deny. Only what differs from config/default.yaml.
#
# Files (make them with `motiond certs /etc/motiond/lab motiond-pc=192.168.10.2 station-1 ...`,
# then write users.txt, mode 0600, one `user:password` a line):
#   /etc/motiond/lab/ca.pem                      the lab CA (every host trusts only it)
#   /etc/motiond/lab/motiond-pc.pem, .key        the simulator PC's certificate and key
#   /etc/motiond/lab/users.txt                   the accounts: alice, bob (operators), observer
#
# Who may do what (edit the account names; each operator has its own two rules):
# - operators (alice, bob): put on their own motiond/cmd/pose/<NAME>, declare their own
#   motiond/clients/<NAME> liveliness token, query every service (srv/*, sim/*);
# - every authenticated account: read motiond/state and motiond/events, query srv/stop and
#   srv/status, see the daemon's motiond/alive token;
# - nobody may subscribe to a command key (motiond/cmd/**) or declare another's client token;
# - a peer without a CA-signed certificate, or without a valid user/password, cannot connect.
# The daemon's prefix must be `motiond` here (the key expressions below spell it).
zenoh:
  prefix: motiond
  listen: tls/192.168.10.2:7447             # the simulator PC's lab interface
  park_by_any_peer: true                    # the ACL admits only operators to srv/park
  session:
    transport:
      link:
        tx: {lease: 1000}                   # a frozen peer is seen within ~1 s
        tls:
          root_ca_certificate: /etc/motiond/lab/ca.pem
          listen_certificate: /etc/motiond/lab/motiond-pc.pem
          listen_private_key: /etc/motiond/lab/motiond-pc.key
          enable_mtls: true                 # peers must present a certificate the CA signed
      auth:
        usrpwd:
          dictionary_file: /etc/motiond/lab/users.txt
    access_control:
      enabled: true
      default_permission: deny
      rules:
        - id: read-state
          messages: [declare_subscriber, put]
          flows: [ingress, egress]
          permission: allow
          key_exprs: [motiond/state, motiond/events]
        - id: see-daemon
          messages: [liveliness_query, liveliness_token, reply]
          flows: [ingress, egress]
          permission: allow
          key_exprs: [motiond/alive]
        - id: daemon-declarations          # the daemon's own subscriptions, told to peers
          messages: [declare_subscriber, declare_liveliness_subscriber]
          flows: [egress]
          permission: allow
          key_exprs: [motiond/cmd/pose/*, motiond/cmd/pose, motiond/cmd/vehicle/*, motiond/clients/*]
        - id: stop-and-status
          messages: [query, reply, declare_queryable]
          flows: [ingress, egress]
          permission: allow
          key_exprs: [motiond/srv/stop, motiond/srv/status]
        - id: services
          messages: [query, reply, declare_queryable]
          flows: [ingress, egress]
          permission: allow
          key_exprs: [motiond/srv/*, motiond/sim/*]
        - id: alice-commands
          messages: [put]
          flows: [ingress]
          permission: allow
          key_exprs: [motiond/cmd/pose/alice, motiond/cmd/vehicle/alice]
        - id: alice-token
          messages: [liveliness_token]
          flows: [ingress]
          permission: allow
          key_exprs: [motiond/clients/alice]
        - id: bob-commands
          messages: [put]
          flows: [ingress]
          permission: allow
          key_exprs: [motiond/cmd/pose/bob, motiond/cmd/vehicle/bob]
        - id: bob-token
          messages: [liveliness_token]
          flows: [ingress]
          permission: allow
          key_exprs: [motiond/clients/bob]
      subjects:
        - id: everyone
          usernames: [alice, bob, observer]
        - id: operators
          usernames: [alice, bob]
        - id: alice
          usernames: [alice]
        - id: bob
          usernames: [bob]
      policies:
        - id: everyone
          rules: [read-state, see-daemon, daemon-declarations, stop-and-status]
          subjects: [everyone]
        - id: operators
          rules: [services]
          subjects: [operators]
        - id: alice
          rules: [alice-commands, alice-token]
          subjects: [alice]
        - id: bob
          rules: [bob-commands, bob-token]
          subjects: [bob]
  # `motiond client` on a lab station: its certificate and the user's account (keep this
  # in the station's own copy of the file, mode 0600, never on the simulator PC)
  client_session:
    transport:
      link:
        tls:
          root_ca_certificate: /etc/motiond/lab/ca.pem
          connect_certificate: /etc/motiond/lab/station-1.pem
          connect_private_key: /etc/motiond/lab/station-1.key
          enable_mtls: true
      auth:
        usrpwd: {user: alice, password: change-me}
# The UDP host adapters (docs/hosts.md) are off on the lab network. To run one here: set
# <kind>_enabled: true with the hosts it reads (<kind>_allowed_hosts; <kind>_listen on the
# address they send to), give the adapter an account named like <kind>_name with its two rules
# (put on motiond/cmd/pose/<NAME>, its motiond/clients/<NAME> token), add it to the operators
# (it engages, parks and resets), and put its credentials in the zenoh.client_session of the
# adapter's copy of this file.
hosts:
  moog_enabled: false
  moog_allowed_hosts: []
  telemetry_enabled: false
  telemetry_allowed_hosts: []
