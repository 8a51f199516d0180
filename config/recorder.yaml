# Parameters of the recorder node (maglev_analysis recorder_node), in
# ros__parameters form, loadable with --ros-args --params-file. Each mirrors a
# ParamSpec of maglev_analysis.recorder_node.SPECS (description, unit, range);
# `ros2 run maglev_analysis recorder --help` prints them. docs/recording.md
# explains the bag layout, the splits and the crash bound.
/**:
  ros__parameters:
    # Topics to record: "name" (type known from docs/architecture.md or looked
    # up in the graph) or "name:pkg/msg/Type". Relative names resolve in the
    # node's namespace (a rig in a namespace records its own topics).
    topics:
      - raw_sample
      - ground_truth
      - state_estimate
      - actuator_command
      - controller_status
      - move_progress
      - /diagnostics
    # Directory in which the bag directory is created (relative to the cwd).
    output_dir: bags
    # Bag directory name; "" = maglev_<YYYYmmdd_HHMMSS>.
    bag_name: ""
    # Close the current MCAP file and start the next one after this much
    # message data (MiB); 0 = off.
    split_size: 0.0
    # ... or after this receive-time span (s; simulated time in lockstep);
    # 0 = off. One file per minute: an hour is 60 files.
    split_duration: 60.0
    # Write the MCAP chunk in progress to the file when this much wall time
    # has passed since the last chunk, or its messages span this much receive
    # time (s). A file cut short is readable up to its last complete chunk, so
    # this bounds what a SIGKILL or power loss loses (./maglev bag recover
    # rebuilds the file).
    chunk_period: 0.5
    # Messages held between the subscription callbacks and the writer thread;
    # a full queue drops (counted on /diagnostics) instead of blocking.
    queue_size: 50000
    # History depth of each recorder subscription (RELIABLE, KEEP_LAST).
    qos_depth: 1000
    # fsync every written chunk, closed file and metadata.yaml (the chunk
    # bound holds against power loss too).
    fsync: true
    # Period (s) of the graph look-up for topics whose type is not known yet.
    discovery_period: 1.0
    # Period (s) of the /diagnostics status (received, written, dropped, ...).
    diagnostics_period: 1.0
