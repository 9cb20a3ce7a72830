# PostgreSQL 15 for the map store: one StatefulSet replica with a volume,
# reached through a headless Service. Use an external (managed) database
# instead by pointing WAYMARK_STORE at it and leaving this file out.
apiVersion: v1
kind: Service
metadata:
  name: waymark-postgres
  labels: {app.kubernetes.io/name: waymark-postgres}
spec:
  clusterIP: None
  selector: {app.kubernetes.io/name: waymark-postgres}
  ports:
    - {name: postgres, port: 5432, targetPort: 5432}
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: waymark-postgres
  labels: {app.kubernetes.io/name: waymark-postgres}
spec:
  serviceName: waymark-postgres
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/name: waymark-postgres}
  template:
    metadata:
      labels: {app.kubernetes.io/name: waymark-postgres}
    spec:
      securityContext: {fsGroup: 999}
      containers:
        - name: postgres
          image: docker.io/library/postgres:15
          ports:
            - {name: postgres, containerPort: 5432}
          env:
            - {name: POSTGRES_USER, value: waymark}
            - {name: POSTGRES_DB, value: waymark}
            - name: POSTGRES_PASSWORD
              valueFrom: {secretKeyRef: {name: waymark-db, key: PGPASSWORD}}
            - {name: PGDATA, value: /var/lib/postgresql/data/pgdata}
          volumeMounts:
            - {name: data, mountPath: /var/lib/postgresql/data}
          readinessProbe:
            exec: {command: [pg_isready, -U, waymark, -d, waymark]}
            periodSeconds: 5
          livenessProbe:
            exec: {command: [pg_isready, -U, waymark, -d, waymark]}
            initialDelaySeconds: 30
            periodSeconds: 10
          # Keyframe clouds and tiles are written in bursts; see the sizing
          # in deploy/README.md.
          resources:
            requests: {cpu: "1", memory: 1Gi}
            limits: {memory: 4Gi}
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: [ReadWriteOnce]
        resources:
          requests: {storage: 100Gi}
