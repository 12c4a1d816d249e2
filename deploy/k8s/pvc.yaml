# The shared volume of the sharded run: the input set under /data/set, the shard folders
# under /data/out/K, the merged metrics under /data/out/merged. Every shard pod mounts it at
# once, so it must be ReadWriteMany (NFS, CephFS, a cloud file store): pick your cluster's
# storage class.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: bev-data
  labels:
    app.kubernetes.io/name: bevrt
spec:
  accessModes: ["ReadWriteMany"]
  resources:
    requests:
      storage: 50Gi
