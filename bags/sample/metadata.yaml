rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    hubbeam.seed: '0'
    hubbeam.tool: hubbeam sim
  duration:
    nanoseconds: 11999000000
  files:
  - duration:
      nanoseconds: 11999000000
    message_count: 85817
    path: sample.mcap
    starting_time:
      nanoseconds_since_epoch: 1000000
  message_count: 85817
  relative_file_paths:
  - sample.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 12000
    topic_metadata:
      name: /hubbeam/plant/truth
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: best_effort
      serialization_format: cdr
      type: hubbeam_msgs/msg/PlantTruth
      type_description_hash: 
        RIHS01_c68ef512233400b4f759652b53b17c2701f8cf560b58a5d7fa092ca9df75b27c
  - message_count: 12000
    topic_metadata:
      name: /hubbeam/encoder
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: best_effort
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 12000
    topic_metadata:
      name: /hubbeam/strain
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: best_effort
      serialization_format: cdr
      type: hubbeam_msgs/msg/StrainGauges
      type_description_hash: 
        RIHS01_ee80f1fdc341ef9439a60cb15aa8218aec01e4f02f79051555435e649175aa71
  - message_count: 12000
    topic_metadata:
      name: /hubbeam/psd
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: best_effort
      serialization_format: cdr
      type: hubbeam_msgs/msg/PsdSpot
      type_description_hash: 
        RIHS01_137e3bc4bba761981d2f79928920afb754811dba6af6bc8b53d52594646fe01e
  - message_count: 12000
    topic_metadata:
      name: /hubbeam/coarse/cmd
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: hubbeam_msgs/msg/StageCommand
      type_description_hash: 
        RIHS01_18fd24f2a23811f5b541ad965dc3cbc756b074cdbd1d0ea3d6a74c904cdc1fb2
  - message_count: 12000
    topic_metadata:
      name: /hubbeam/fine/cmd
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: hubbeam_msgs/msg/StageCommand
      type_description_hash: 
        RIHS01_18fd24f2a23811f5b541ad965dc3cbc756b074cdbd1d0ea3d6a74c904cdc1fb2
  - message_count: 3
    topic_metadata:
      name: /hubbeam/pointing/stage_request
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: hubbeam_msgs/msg/StageRequest
      type_description_hash: 
        RIHS01_212888a5e0225c190a50722603387411a892cbd7684c47b0ec3dbf26010eba01
  - message_count: 12000
    topic_metadata:
      name: /hubbeam/motor/cmd
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: hubbeam_msgs/msg/MotorCommand
      type_description_hash: 
        RIHS01_d68ba1148b4154f9de01579ac940b29850758fc625d8cdd67e6d8d8f8e168a66
  - message_count: 1202
    topic_metadata:
      name: /hubbeam/pointing/status
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: transient_local
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: hubbeam_msgs/msg/PointingStatus
      type_description_hash: 
        RIHS01_315feeb80d2cc7f8d82b30b3afc912ec24a825eb788d172c281ad6cbaa876ead
  - message_count: 12
    topic_metadata:
      name: /diagnostics
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: diagnostic_msgs/msg/DiagnosticArray
      type_description_hash: 
        RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e
  - message_count: 600
    topic_metadata:
      name: /tf
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: tf2_msgs/msg/TFMessage
      type_description_hash: 
        RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087
  version: 9
