# Settings every replica shares. The store URI carries no password: libpq
# reads PGPASSWORD from the waymark-db Secret.
apiVersion: v1
kind: ConfigMap
metadata:
  name: waymark
  labels: {app.kubernetes.io/name: waymark}
data:
  WAYMARK_STORE: postgresql://waymark@waymark-postgres:5432/waymark?sslmode=disable
  # 2 CPUs carry 3-4 sessions at 10 Hz (deploy/README.md, sizing).
  WAYMARK_MAX_SESSIONS: "4"
  # A dead replica's maps move within a poll; a stopped one's within the
  # timeout plus a poll.
  WAYMARK_OWNERSHIP_POLL_S: "2"
  WAYMARK_OWNERSHIP_TIMEOUT_S: "10"
  WAYMARK_DRAIN_SECONDS: "10"
