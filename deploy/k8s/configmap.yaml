# The service configs and the Cyclone DDS config: the same files as deploy/compose/ (tests/
# deploy_test.cc checks that they are identical and load with the binaries). Regenerate with
#   kubectl create configmap rpl-config -n rpl --from-file=deploy/compose/replay.yaml \
#     --from-file=deploy/compose/learner.yaml --from-file=deploy/compose/actor.yaml \
#     --from-file=deploy/compose/cyclonedds.xml --dry-run=client -o yaml
# Mounted at /etc/rpl in every rpl pod. The Service names rpl-replay, rpl-learner and
# rpl-replay-dds (headless: the replay pod's own IP, the DDS peer) match the compose service
# names and network alias, so one set of files serves both.
apiVersion: v1
kind: ConfigMap
metadata:
  name: rpl-config
  namespace: rpl
  labels:
    app.kubernetes.io/part-of: rpl-powertrain
data:
  replay.yaml: |
    # rpl-replay in the compose fleet (deploy/docker-compose.yml) and the Kubernetes manifests
    # (deploy/k8s/): every key as in deploy/config/replay.yaml. Sized like deploy/config/fleet.yaml
    # (the same topology as `rpl fleet up`).

    # Fixed ports inside the container: gRPC ReplayService 50051, Prometheus metrics 9464.
    listen_address: 0.0.0.0:50051
    metrics_address: 0.0.0.0:9464

    # Mutual TLS: the server certificate, and only clients of the fleet CA (the learner). The
    # files are the init service's (compose/pki.sh; in Kubernetes the Secret rpl-tls-servers),
    # mounted read-only at /var/lib/rpl/tls.
    tls:
      ca: /var/lib/rpl/tls/ca.crt
      cert: /var/lib/rpl/tls/server.crt
      key: /var/lib/rpl/tls/server.key

    dds:
      domain_id: 0               # the actors' domain; CYCLONEDDS_URI (cyclonedds.xml) is the transport
      topic: rpl_experience
      max_pending_chunks: 1024

    agent: rpl
    sequence_length: 16          # the learner's sequence_length
    discount: 0.95               # the learner's mpo.discount

    table:
      max_size: 20000
      seed: 0

    rate_limiter:
      min_size_to_sample: 100
      samples_per_insert: 4
      error_buffer: 400

    durability:
      # On the rpl-replay-data volume: the write-ahead log and snapshots (docs/reliability.md);
      # a restart, even after kill -9, recovers every acknowledged step.
      dir: /var/lib/rpl/replay/data
      fsync: every_chunk
    checkpoint:
      # On the rpl-replay-data volume: restored when the container restarts.
      path: /var/lib/rpl/replay/table.ckpt
      period_s: 300
  learner.yaml: |
    # rpl-learner in the compose fleet (deploy/docker-compose.yml) and the Kubernetes manifests
    # (deploy/k8s/): every key as in deploy/config/learner.yaml. Sized like deploy/config/fleet.yaml.

    agent: rpl
    # The replay service by its compose service name (a Kubernetes Service of the same name).
    replay_address: rpl-replay:50051
    # Fixed ports inside the container: the PolicyService (the vehicles' endpoint) 50052,
    # Prometheus metrics 9464.
    listen_address: 0.0.0.0:50052
    metrics_address: 0.0.0.0:9464
    # On the rpl-learner-data volume: checkpoint/ (restored on restart) and policy_versions/.
    out_dir: /var/lib/rpl/learner

    # Mutual TLS on both links: the PolicyService presents the server certificate and serves only
    # certificates of fleet `rpl` (each actor's for its own vehicles); the replay client presents
    # the learner's certificate. The files are the init service's (compose/pki.sh; in Kubernetes
    # the Secret rpl-tls-servers), mounted read-only at /var/lib/rpl/tls.
    fleet: rpl
    tls:
      ca: /var/lib/rpl/tls/ca.crt
      cert: /var/lib/rpl/tls/server.crt
      key: /var/lib/rpl/tls/server.key
      client_cert: /var/lib/rpl/tls/learner.crt
      client_key: /var/lib/rpl/tls/learner.key
    # Every published version is signed with this key (`rpl keygen`; mounted into the learner
    # only; in Kubernetes copied from the Secret rpl-signing-key with mode 0600).
    signing_key_path: /var/lib/rpl/signing/policy_signing_key.pem

    batch_transitions: 1024
    sequence_length: 16          # the replay service's sequence_length
    publish_every_updates: 50
    checkpoint_every_updates: 500
    max_updates: 0               # until stopped
    critic_loss_threshold: 0.1
    seed: 1

    mpo:
      hidden_sizes: [128, 128]
      num_samples: 20
      discount: 0.95             # the replay service's discount
      epsilon_mean: 0.001
      initial_std: 0.011

    sim: {}
  actor.yaml: |
    # rpl-actor in the compose fleet (deploy/docker-compose.yml, services rpl-actor-0, -1, -2) and
    # the Kubernetes StatefulSet (deploy/k8s/): every key as in deploy/config/actor.yaml.

    # auto: this container's (pod's) host name, rpl-actor-0, rpl-actor-1, ... (the compose
    # services' hostname, the Kubernetes StatefulSet's pod names), so that every replica is its own
    # vehicle group (vehicles "<host>-v0" ...) with the certificate of that id.
    actor_id: auto
    vehicles: 4
    agent: rpl
    # The learner's PolicyService by its compose service name (a Kubernetes Service of the same name).
    policy_address: rpl-learner:50052
    # Fixed port inside the container: Prometheus metrics 9464.
    metrics_address: 0.0.0.0:9464

    # Mutual TLS to the learner with this actor's own certificate (spiffe://rpl/rpl/actor/<id>;
    # the learner serves it its own vehicles only), and signed versions only: the learner's public
    # key (require_signed defaults to true with a key). The init service (compose/pki.sh) gives
    # each actor its own directory, mounted read-only at /var/lib/rpl/tls; in Kubernetes an init
    # container copies the pod's pair from the Secret rpl-tls-actors.
    tls:
      ca: /var/lib/rpl/tls/ca.crt
      cert: /var/lib/rpl/tls/actor.crt
      key: /var/lib/rpl/tls/actor.key
    policy_public_keys: [/var/lib/rpl/tls/policy_signing_key.pub.pem]

    dds:
      domain_id: 0               # the replay service's domain
      topic: rpl_experience
      telemetry_topic: rpl_telemetry

    chunk_steps: 25
    routes: [ftp75+hudds]
    noise: true
    eval_every_episodes: 2       # every other drive: the policy's mode on the noise-free route
    max_episodes: 0              # until stopped
    realtime_factor: 0           # as fast as the CPU allows; 1 = real time
    seed: 1                      # with actor_id: each replica draws its own vehicles and noise

    sim:
      dt_s: 0.2
      fleet:
        mass_kg: [8000, 14000]
        rolling_resistance: [0.012, 0.018]
        drag_coefficient: [0.7, 0.9]
  cyclonedds.xml: |
    <?xml version="1.0" encoding="UTF-8"?>
    <!-- Cyclone DDS between containers (deploy/docker-compose.yml) and pods (deploy/k8s/): unicast
         only, since bridge and overlay networks usually drop multicast. Every process sends its
         participant announcements (SPDP) to the peers below; the replay service learns each
         actor's address from the announcement it receives and answers it directly, so the actors
         need only the replay service's name, and scaling the actors needs no change here.
         rpl-replay-dds is the replay container's network alias in docker-compose.yml and the
         headless Service of the replay pod in deploy/k8s/ (it resolves to the pod's own IP), so
         this one file serves both.
         ParticipantIndex auto gives each DDS participant on a host its own unicast port pair;
         a peer without a port is sent to the ports of participant indices 0..MaxAutoParticipantIndex.
         A name that does not resolve yet is skipped with a warning ("unknown address"): the
         compose file starts the actors once rpl-replay is healthy. -->
    <CycloneDDS xmlns="https://cdds.io/config">
      <Domain Id="any">
        <General>
          <AllowMulticast>false</AllowMulticast>
        </General>
        <Discovery>
          <ParticipantIndex>auto</ParticipantIndex>
          <MaxAutoParticipantIndex>50</MaxAutoParticipantIndex>
          <!-- Announcements every 5 s (default 30 s): a restarted replay service is found again
               quickly. -->
          <SPDPInterval>5s</SPDPInterval>
          <Peers>
            <Peer address="rpl-replay-dds"/>
          </Peers>
        </Discovery>
      </Domain>
    </CycloneDDS>
