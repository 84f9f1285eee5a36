# deploy/rdar --slurm on a throwaway cluster (munged, slurmctld, 3 slurmd in network namespaces).
# Skips where Slurm, munge or namespaces are missing (slurm_cluster.sh check). Two jobs (plain and
# with DDS Security): 2-4 min on a loaded 2-core machine.
rdar_test(slurm_test SOURCES slurm_test.cc DEPS rdar_testing rdar_msgconv TIMEOUT 600)
