# The actors: a StatefulSet of vehicle groups, rpl-actor-0, rpl-actor-1, ... Each pod names its
# vehicles after its pod name (actor_id: auto in the ConfigMap's actor.yaml) and presents the
# certificate of that id (spiffe://rpl/rpl/actor/rpl-actor-N) to the learner, which serves it
# only its own vehicles. Scale with
#   kubectl -n rpl scale statefulset rpl-actor --replicas=N
# after issuing certificates for ids rpl-actor-0 .. rpl-actor-(N-1) (RPL_ACTOR_IDS of
# compose/pki.sh and the files of the rpl-tls-actors Secret in kustomization.yaml). The
# headless Service only governs the StatefulSet: the actors serve nothing but metrics, which
# Prometheus finds through the pod annotations.
apiVersion: v1
kind: Service
metadata:
  name: rpl-actor
  namespace: rpl
  labels:
    app.kubernetes.io/name: rpl-actor
    app.kubernetes.io/part-of: rpl-powertrain
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/name: rpl-actor
  ports:
    - name: metrics
      port: 9464
      protocol: TCP
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: rpl-actor
  namespace: rpl
  labels:
    app.kubernetes.io/name: rpl-actor
    app.kubernetes.io/part-of: rpl-powertrain
spec:
  serviceName: rpl-actor
  replicas: 3
  # The groups are independent: start and stop them all at once.
  podManagementPolicy: Parallel
  selector:
    matchLabels:
      app.kubernetes.io/name: rpl-actor
  template:
    metadata:
      labels:
        app.kubernetes.io/name: rpl-actor
        app.kubernetes.io/part-of: rpl-powertrain
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
    spec:
      # SIGTERM: the actor flushes its experience to the replay service.
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      initContainers:
        # This pod's share of the rpl-tls-actors Secret, under the names actor.yaml reads: the
        # CA, the learner's public key and the pair of the actor id = the pod's host name
        # (mode 0600, in memory). The other actors' keys are not copied.
        - name: tls
          image: rpl-powertrain:latest
          imagePullPolicy: IfNotPresent
          command:
            - sh
            - -c
            - >-
              set -e; id=$(hostname); s=/var/run/rpl/tls-actors; d=/var/lib/rpl/tls;
              test -f $s/actor-$id.crt || { echo "no certificate actor-$id.crt in the Secret rpl-tls-actors" >&2; exit 1; };
              cp $s/ca.crt $s/policy_signing_key.pub.pem $d/;
              cp $s/actor-$id.crt $d/actor.crt; cp $s/actor-$id.key $d/actor.key;
              chmod 600 $d/*
          volumeMounts:
            - name: tls-actors
              mountPath: /var/run/rpl/tls-actors
              readOnly: true
            - name: tls
              mountPath: /var/lib/rpl/tls
        # Cyclone DDS resolves its peer (rpl-replay-dds) once, at start: wait until the replay
        # service serves (over mutual TLS, with this actor's certificate), so that the name
        # resolves to the replay pod.
        - name: wait-for-replay
          image: rpl-powertrain:latest
          imagePullPolicy: IfNotPresent
          command: ["sh", "-c", "until rpl health --grpc rpl-replay:50051 --tls-ca /var/lib/rpl/tls/ca.crt --tls-cert /var/lib/rpl/tls/actor.crt --tls-key /var/lib/rpl/tls/actor.key; do sleep 2; done"]
          volumeMounts:
            - name: tls
              mountPath: /var/lib/rpl/tls
              readOnly: true
      containers:
        - name: rpl-actor
          image: rpl-powertrain:latest
          imagePullPolicy: IfNotPresent
          command: ["rpl-actor", "--config", "/etc/rpl/actor.yaml"]
          env:
            - name: CYCLONEDDS_URI
              value: file:///etc/rpl/cyclonedds.xml
          ports:
            - name: metrics
              containerPort: 9464
              protocol: TCP
          readinessProbe:
            httpGet:
              path: /metrics
              port: metrics
            periodSeconds: 10
          livenessProbe:
            httpGet:
              path: /metrics
              port: metrics
            initialDelaySeconds: 30
            periodSeconds: 20
            failureThreshold: 3
          resources:
            requests:
              cpu: "1"
              memory: 512Mi
          volumeMounts:
            - name: config
              mountPath: /etc/rpl
              readOnly: true
            - name: tls
              mountPath: /var/lib/rpl/tls
              readOnly: true
      volumes:
        - name: config
          configMap:
            name: rpl-config
        # ca.crt, policy_signing_key.pub.pem, actor-<id>.crt/.key of every actor id
        # (kustomization.yaml's secretGenerator).
        - name: tls-actors
          secret:
            secretName: rpl-tls-actors
            defaultMode: 0440
        - name: tls
          emptyDir:
            medium: Memory
