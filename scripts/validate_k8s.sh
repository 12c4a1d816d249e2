#!/bin/bash
# Validates the Kubernetes manifests of deploy/k8s/ against the Kubernetes API schemas of a
# pinned release (kubernetes-validate from PyPI, strict: unknown fields are errors), then
# checks what the schemas cannot: the shard wiring between the manifests.
#
#   scripts/validate_k8s.sh [--quiet] [FILE.yaml ...]   (default: deploy/k8s/*.yaml)
#
# Environment: K8S_VERSION (the schemas' release) [1.33.0]; PYTHON, a Python that has
# kubernetes_validate and yaml [python3, else a venv made in target/k8s-venv from
# deploy/requirements.txt]. Exit 0 only when every file validates and the checks hold.
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
version=${K8S_VERSION:-1.33.0}
opts=()
files=()
for a in "$@"; do
    case $a in
    -*) opts+=("$a") ;; # kubernetes-validate's own options (--quiet, --no-warn)
    *) files+=("$a") ;;
    esac
done
if ((${#files[@]} == 0)); then
    files=("$root"/deploy/k8s/*.yaml)
fi

py=${PYTHON:-python3}
if ! "$py" -c 'import kubernetes_validate, yaml' 2>/dev/null; then
    venv=${BEVRT_K8S_VENV:-$root/target/k8s-venv}
    if ! "$venv/bin/python" -c 'import kubernetes_validate, yaml' 2>/dev/null; then
        echo "validate_k8s: installing deploy/requirements.txt into $venv" >&2
        python3 -m venv "$venv"
        "$venv/bin/pip" install -q -r "$root/deploy/requirements.txt"
    fi
    py=$venv/bin/python
fi

echo "validate_k8s: ${#files[@]} files against Kubernetes $version (strict)"
"$py" -m kubernetes_validate --strict --kubernetes-version "$version" "${opts[@]}" "${files[@]}"

# Cross-file checks: the schemas accept a Job whose shard count disagrees with its command.
"$py" - "${files[@]}" <<'PY'
import sys
import yaml

docs = []
for path in sys.argv[1:]:
    with open(path) as f:
        docs += [(path, d) for d in yaml.safe_load_all(f) if d]

errors = []
def check(ok, msg):
    if not ok:
        errors.append(msg)

def env(container, name):
    for e in container.get("env", []):
        if e["name"] == name:
            return e.get("value")
    return None

jobs = {d["metadata"]["name"]: (p, d) for p, d in docs if d["kind"] == "Job"}
claims = {d["metadata"]["name"] for p, d in docs if d["kind"] == "PersistentVolumeClaim"}
check("run-bev" in jobs, "no Job `run-bev`")
check("merge-bev" in jobs, "no Job `merge-bev`")
if "run-bev" in jobs:
    p, job = jobs["run-bev"]
    spec = job["spec"]
    n = spec.get("completions")
    check(spec.get("completionMode") == "Indexed", f"{p}: run-bev must be an Indexed Job")
    check(spec.get("parallelism", 1) <= n, f"{p}: parallelism above completions")
    c = spec["template"]["spec"]["containers"][0]
    cmd = " ".join(c.get("command", []) + c.get("args", []))
    check(env(c, "SHARDS") == str(n), f"{p}: SHARDS={env(c, 'SHARDS')} but completions={n}")
    check("--shard \"${JOB_COMPLETION_INDEX}/${SHARDS}\"" in cmd, f"{p}: the command does not pass --shard JOB_COMPLETION_INDEX/SHARDS")
    check("--resume" in cmd, f"{p}: the command does not pass --resume (a retried pod would redo its frames)")
    check('--out "/data/out/${JOB_COMPLETION_INDEX}"' in cmd, f"{p}: each index needs its own --out")
    if "merge-bev" in jobs:
        mp, merge = jobs["merge-bev"]
        mc = merge["spec"]["template"]["spec"]["containers"][0]
        check(env(mc, "SHARDS") == str(n), f"{mp}: SHARDS={env(mc, 'SHARDS')} but run-bev has {n} completions")
        waits = " ".join(" ".join(i.get("command", []) + i.get("args", []))
                         for i in merge["spec"]["template"]["spec"].get("initContainers", []))
        check("job/run-bev" in waits, f"{mp}: no init container waits for job/run-bev")
for name, (p, job) in jobs.items():
    for v in job["spec"]["template"]["spec"].get("volumes", []):
        claim = v.get("persistentVolumeClaim", {}).get("claimName")
        check(claim is None or claim in claims, f"{p}: {name} mounts claim `{claim}`, which no file defines")
for e in errors:
    print(f"validate_k8s: {e}", file=sys.stderr)
if errors:
    sys.exit(1)
print(f"validate_k8s: shard wiring consistent ({len(docs)} objects)")
PY
