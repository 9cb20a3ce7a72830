# Placeholders: replace every value before applying (or create the Secrets
# with `kubectl create secret`, see deploy/README.md). Nothing real is kept here.
apiVersion: v1
kind: Secret
metadata:
  name: waymark-db
  labels: {app.kubernetes.io/name: waymark}
type: Opaque
stringData:
  PGPASSWORD: change-me
---
# The server certificate (its names must include the Service name, waymark)
# and the CA the probes and clients trust. ca.crt also serves as the client
# CA if mutual TLS is turned on (--tls-client-ca).
apiVersion: v1
kind: Secret
metadata:
  name: waymark-tls
  labels: {app.kubernetes.io/name: waymark}
type: kubernetes.io/tls
stringData:
  tls.crt: "-----BEGIN CERTIFICATE-----\nreplace me\n-----END CERTIFICATE-----\n"
  tls.key: "-----BEGIN PRIVATE KEY-----\nreplace me\n-----END PRIVATE KEY-----\n"
  ca.crt: "-----BEGIN CERTIFICATE-----\nreplace me\n-----END CERTIFICATE-----\n"
---
# API keys for clients of the fleet (wmk_<id>_<secret>), mounted by nothing
# in the server: the store keeps only their hashes. The bootstrap Job prints
# the first admin key once; keep it here for in-cluster clients.
apiVersion: v1
kind: Secret
metadata:
  name: waymark-keys
  labels: {app.kubernetes.io/name: waymark}
type: Opaque
stringData:
  admin: replace-with-the-key-the-bootstrap-job-printed
