"""flexrobot_fatigue: fatigue lifetime of a stress history by critical cutting plane, rainflow,
Haigh/Woehler and Palmgren-Miner (paper section 4, Algorithm 2). Stands alone: no flexrobot_sim."""
