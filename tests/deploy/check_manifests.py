#!/usr/bin/python3
"""Checks deploy/k8s and deploy/compose.yaml without a cluster.

kubectl parses every manifest client-side (`kubectl label --local
--dry-run=client -o json`: the offline path; `apply --dry-run=client` still
asks a server for its API list). The parsed objects are then held to what a
cluster would only reveal at run time: every Secret, ConfigMap and key that
is referenced exists, selectors select the pod template, Service ports name
container ports, every container asks for CPU and memory, and both probes
run the real `waymarkd --health-check` with flags that waymarkd accepts.
The compose file gets the same care: two replicas on the PostgreSQL 15
service, volumes, the key bootstrap before the replicas.

usage: check_manifests.py DEPLOY_DIR WAYMARKD
"""
import json
import subprocess
import sys

import yaml

failures = []


def check(condition, message):
    if not condition:
        failures.append(message)
    return condition


def kubectl_objects(directory):
    out = subprocess.run(
        ["kubectl", "label", "--local", "--dry-run=client", "-o", "json", "-f", directory,
         "waymark.check=parsed"],
        capture_output=True, text=True, check=False)
    if out.returncode != 0:
        sys.exit(f"kubectl could not parse {directory}: {out.stderr.strip()}")
    decoder, text, objects, at = json.JSONDecoder(), out.stdout, [], 0
    while at < len(text):
        while at < len(text) and text[at].isspace():
            at += 1
        if at == len(text):
            break
        obj, at = decoder.raw_decode(text, at)
        objects.extend(obj["items"] if obj.get("kind") == "List" else [obj])
    return objects


def probe_flags_accepted(waymarkd, command, where):
    """Runs the probe against a port nobody serves: 1 (not serving) means the
    flags parsed; 2 is a usage error."""
    if not check(command[:2] == ["waymarkd", "--health-check"],
                 f"{where}: the probe is not waymarkd --health-check: {command}"):
        return
    args = [waymarkd] + command[1:]
    args[2] = "127.0.0.1:1"  # nothing listens there
    code = subprocess.run(args + ["--timeout", "1"], capture_output=True, check=False).returncode
    check(code == 1, f"{where}: waymarkd refused the probe's flags (exit {code}): {command}")


def server_args_accepted(waymarkd, args, values, where):
    """Parses the server's arguments with the real waymarkd: with --help last,
    it stops at that flag (exit 0) only when every flag before it parsed;
    an unknown flag or a bad value is exit 2. $(VAR)s take their ConfigMap
    values (a Secret's, unknown here, a placeholder)."""
    expanded = []
    for arg in args:
        while "$(" in arg:
            head, rest = arg.split("$(", 1)
            var, tail = rest.split(")", 1)
            arg = head + values.get(var, "placeholder") + tail
        expanded.append(arg)
    code = subprocess.run([waymarkd] + expanded + ["--help"], capture_output=True,
                          check=False).returncode
    check(code == 0, f"{where}: waymarkd refused its arguments (exit {code}): {expanded}")


def check_kubernetes(directory, waymarkd):
    objects = kubectl_objects(directory)
    by_kind = {}
    for o in objects:
        by_kind.setdefault(o["kind"], {})[o["metadata"]["name"]] = o
    for kind in ["Deployment", "Service", "ConfigMap", "Secret", "StatefulSet"]:
        check(kind in by_kind, f"no {kind} in {directory}")

    def keys_of(kind, name):
        o = by_kind.get(kind, {}).get(name)
        if not check(o is not None, f"{kind} {name} is referenced but not defined"):
            return set()
        return set(o.get("data", {})) | set(o.get("stringData", {}))

    workloads = list(by_kind.get("Deployment", {}).values()) + \
        list(by_kind.get("StatefulSet", {}).values())
    for w in workloads:
        name = f"{w['kind']} {w['metadata']['name']}"
        template = w["spec"]["template"]
        labels = template["metadata"].get("labels", {})
        for k, v in w["spec"]["selector"]["matchLabels"].items():
            check(labels.get(k) == v, f"{name}: the selector {k}={v} misses the pod template")
        for volume in template["spec"].get("volumes", []):
            if "secret" in volume:
                keys_of("Secret", volume["secret"]["secretName"])
        for c in template["spec"]["containers"]:
            where = f"{name} container {c['name']}"
            requests = c.get("resources", {}).get("requests", {})
            check("cpu" in requests and "memory" in requests, f"{where}: no CPU/memory request")
            env_names = {e["name"] for e in c.get("env", [])}
            for source in c.get("envFrom", []):
                if "configMapRef" in source:
                    env_names |= keys_of("ConfigMap", source["configMapRef"]["name"])
                if "secretRef" in source:
                    env_names |= keys_of("Secret", source["secretRef"]["name"])
            for e in c.get("env", []):
                ref = e.get("valueFrom", {}).get("secretKeyRef")
                if ref:
                    check(ref["key"] in keys_of("Secret", ref["name"]),
                          f"{where}: Secret {ref['name']} has no key {ref['key']}")
            for arg in c.get("args", []) + c.get("command", []):
                if "$(" in arg:
                    var = arg.split("$(", 1)[1].split(")", 1)[0]
                    check(var in env_names, f"{where}: {arg} names {var}, which no env gives")
            if w["kind"] == "Deployment":
                check(w["spec"]["template"]["spec"].get("securityContext", {}).get("runAsNonRoot"),
                      f"{name}: does not demand a non-root user")
                values = {}
                for source in c.get("envFrom", []):
                    if "configMapRef" in source:
                        values.update(by_kind.get("ConfigMap", {})
                                      .get(source["configMapRef"]["name"], {}).get("data", {}))
                if c.get("args"):
                    server_args_accepted(waymarkd, c["args"], values, f"{where} args")
                for probe in ["readinessProbe", "livenessProbe"]:
                    command = c.get(probe, {}).get("exec", {}).get("command")
                    if check(command, f"{where}: no exec {probe}"):
                        probe_flags_accepted(waymarkd, command, f"{where} {probe}")
        if w["kind"] == "StatefulSet":
            headless = by_kind.get("Service", {}).get(w["spec"]["serviceName"])
            check(headless is not None and headless["spec"].get("clusterIP") == "None",
                  f"{name}: serviceName is not a headless Service")

    for s in by_kind.get("Service", {}).values():
        selected = [w for w in workloads
                    if all(w["spec"]["template"]["metadata"]["labels"].get(k) == v
                           for k, v in s["spec"]["selector"].items())]
        if not check(selected, f"Service {s['metadata']['name']} selects no workload"):
            continue
        port_names = {p.get("name") for w in selected
                      for c in w["spec"]["template"]["spec"]["containers"]
                      for p in c.get("ports", [])}
        for p in s["spec"]["ports"]:
            target = p.get("targetPort")
            if isinstance(target, str):
                check(target in port_names,
                      f"Service {s['metadata']['name']}: no container port named {target}")
    return len(objects)


def check_compose(path, waymarkd):
    with open(path, encoding="utf-8") as f:
        compose = yaml.safe_load(f)
    services = compose["services"]
    postgres = services.get("postgres", {})
    check(str(postgres.get("image", "")).endswith("postgres:15"), "compose: postgres is not 15")
    replicas = [n for n, s in services.items()
                if s.get("command") and "--grpc" in s["command"]]
    check(len(replicas) == 2, f"compose: {len(replicas)} waymarkd replicas, not 2")
    for n in replicas:
        s = services[n]
        store = s["command"][s["command"].index("--store") + 1]
        check(store.startswith("postgresql://") and "@postgres:" in store,
              f"compose {n}: the store is not the postgres service: {store}")
        check(s["depends_on"].get("keys", {}).get("condition") ==
              "service_completed_successfully", f"compose {n}: starts before the key bootstrap")
        probe_flags_accepted(waymarkd, s["healthcheck"]["test"][1:], f"compose {n} healthcheck")
    ports = [p for n in replicas for p in services[n].get("ports", [])]
    check(len(set(ports)) == len(ports) == 2, f"compose: replica ports clash: {ports}")
    check("admin create-key" in " ".join(services.get("keys", {}).get("command", [])),
          "compose: the keys service does not create a key")
    declared = set(compose.get("volumes", {}))
    for n, s in services.items():
        for v in s.get("volumes", []):
            source = v.split(":", 1)[0]
            if not source.startswith(("/", ".")):
                check(source in declared, f"compose {n}: volume {source} is not declared")
    return len(services)


def main():
    deploy, waymarkd = sys.argv[1], sys.argv[2]
    objects = check_kubernetes(deploy + "/k8s", waymarkd)
    services = check_compose(deploy + "/compose.yaml", waymarkd)
    for f in failures:
        print("FAIL:", f)
    print(f"{objects} Kubernetes objects, {services} compose services checked; "
          f"{len(failures)} problem(s)")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
