# deploy/rdar --slurm on a throwaway cluster (munged, slurmctld, 3 slurmd in network namespaces).
# Skips where Slurm, munge or namespaces are missing (slurm_cluster.sh check).
rdar_test(slurm_test SOURCES slurm_test.cc DEPS rdar_testing rdar_msgconv TIMEOUT 400)
