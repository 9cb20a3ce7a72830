# Settings every replica shares. The store URI carries no password: libpq
# reads PGPASSWORD from the waymark-db Secret.
apiVersion: v1
kind: ConfigMap
metadata:
  name: waymark
  labels: {app.kubernetes.io/name: waymark}
data:
  WAYMARK_STORE: postgresql://waymark@waymark-postgres:5432/waymark?sslmode=disable
  WAYMARK_MAX_SESSIONS: "64"
  WAYMARK_DRAIN_SECONDS: "10"
