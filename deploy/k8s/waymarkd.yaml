# waymarkd replicas behind one Service. Every replica takes sessions and
# reads; they share the PostgreSQL store.
apiVersion: v1
kind: Service
metadata:
  name: waymark
  labels: {app.kubernetes.io/name: waymark}
spec:
  selector: {app.kubernetes.io/name: waymark}
  ports:
    - {name: grpc, port: 50051, targetPort: grpc, appProtocol: grpc}
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: waymark
  labels: {app.kubernetes.io/name: waymark}
spec:
  replicas: 2
  selector:
    matchLabels: {app.kubernetes.io/name: waymark}
  strategy:
    rollingUpdate: {maxUnavailable: 0, maxSurge: 1}
  template:
    metadata:
      labels: {app.kubernetes.io/name: waymark}
    spec:
      # SIGTERM drains: health NOT_SERVING (the readiness probe takes the pod
      # out of the Service), then in-flight calls get WAYMARK_DRAIN_SECONDS.
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
      containers:
        - name: waymarkd
          image: localhost/waymark:dev
          # waymarkd takes each flag and its value as two arguments.
          args: [--grpc, "0.0.0.0:50051", --store, $(WAYMARK_STORE),
                 --max-sessions, $(WAYMARK_MAX_SESSIONS), --drain-seconds, $(WAYMARK_DRAIN_SECONDS),
                 --replica-name, $(POD_NAME),
                 --ownership-poll-s, $(WAYMARK_OWNERSHIP_POLL_S),
                 --ownership-timeout-s, $(WAYMARK_OWNERSHIP_TIMEOUT_S),
                 --tls-cert, /etc/waymark/tls/tls.crt, --tls-key, /etc/waymark/tls/tls.key]
          env:
            - name: POD_NAME
              valueFrom: {fieldRef: {fieldPath: metadata.name}}
          envFrom:
            - configMapRef: {name: waymark}
            - secretRef: {name: waymark-db}
          ports:
            - {name: grpc, containerPort: 50051}
          volumeMounts:
            - {name: tls, mountPath: /etc/waymark/tls, readOnly: true}
          # The gRPC health service over TLS, asked by waymarkd itself: the
          # kubelet's own gRPC probe speaks no TLS.
          readinessProbe:
            exec:
              command: [waymarkd, --health-check, "127.0.0.1:50051", --service, waymark.v1.MapService,
                        --tls-ca, /etc/waymark/tls/ca.crt, --tls-server-name, waymark]
            periodSeconds: 5
            timeoutSeconds: 4
            failureThreshold: 2
          livenessProbe:
            exec:
              command: [waymarkd, --health-check, "127.0.0.1:50051",
                        --tls-ca, /etc/waymark/tls/ca.crt, --tls-server-name, waymark]
            initialDelaySeconds: 10
            periodSeconds: 10
            timeoutSeconds: 4
            failureThreshold: 3
          # From bench_server (deploy/README.md, sizing): 46.6 ms of server CPU
          # a 64-beam scan, so 2 CPUs carry 3-4 sessions at 10 Hz; 4 sessions
          # peaked at 599 MB. WAYMARK_MAX_SESSIONS (ConfigMap) caps it at 4.
          resources:
            requests: {cpu: "2", memory: 1Gi}
            limits: {memory: 4Gi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
      volumes:
        - name: tls
          secret: {secretName: waymark-tls}
---
# The first admin key: creates the schema and the key once and prints it in
# the Job's log (the only time it is shown); copy it into waymark-keys.
apiVersion: batch/v1
kind: Job
metadata:
  name: waymark-bootstrap-key
  labels: {app.kubernetes.io/name: waymark}
spec:
  backoffLimit: 6
  ttlSecondsAfterFinished: 3600
  template:
    spec:
      restartPolicy: OnFailure
      securityContext: {runAsNonRoot: true, runAsUser: 10001}
      containers:
        - name: create-key
          image: localhost/waymark:dev
          command: [waymark, admin, create-key, --store, $(WAYMARK_STORE), --tenant, fleet, --role, admin]
          envFrom:
            - configMapRef: {name: waymark}
            - secretRef: {name: waymark-db}
          resources:
            requests: {cpu: 100m, memory: 128Mi}
