"""The base layer every flexrobot package shares: errors, user files and paths, the topic contract,
the CDR codec, MCAP reading and writing, and the command shell. It imports neither the simulation
nor the fatigue logic (layers: flexrobot_common <- flexrobot_fatigue <- flexrobot_sim)."""
