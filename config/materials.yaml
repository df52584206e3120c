# Fatigue materials for flexrobot_fatigue (SI units: Pa, kg/m3; M_sigma, k, N_D dimensionless).
#
#   E, G      elastic moduli                          density   mass density
#   R_m       tensile strength (minimum)              R_e       yield strength / 0.2 % proof stress (minimum)
#   sigma_W   fully reversed (R = -1) endurance amplitude of the unnotched, polished material:
#             sigma_W = f_W,sigma * R_m with f_W,sigma = 0.45 (steel other than case-hardening,
#             stainless and forging steel) and 0.30 (wrought aluminium) per the FKM guideline
#             "Analytical strength assessment", 6th ed. (2012), ch. 2.2 / 4.2 (material properties).
#   M_sigma   mean-stress sensitivity, FKM ch. 2.4 / 4.4: M = a_M 1e-3 R_m/MPa + b_M,
#             a_M = 0.35, b_M = -0.1 (steel); a_M = 1.0, b_M = -0.04 (wrought aluminium).
#   k, N_D    slope and knee cycle number of the synthetic Woehler line for normal stress,
#             FKM component S-N curve: k_sigma = 5, N_D,sigma = 1e6 (steel and aluminium).
#
# No component factors (surface roughness, size, notch, safety) are applied: the values describe
# the material. For a component, pass your own file with reduced sigma_W (same schema).
materials:
  S355:
    E: 210.0e+9
    G: 81.0e+9
    density: 7850.0
    R_m: 470.0e+6
    R_e: 355.0e+6
    sigma_W: 211.5e+6        # 0.45 * 470 MPa
    M_sigma: 0.0645          # 0.35 * 0.470 - 0.1
    k: 5.0
    N_D: 1.0e+6
    source: >-
      Structural steel S355J2, EN 10025-2:2019, nominal thickness 3..16 mm: R_eH >= 355 MPa,
      R_m 470..630 MPa (minimum used). E, G, density: EN 1993-1-1:2005, 3.2.6.
      sigma_W, M_sigma, k, N_D: FKM guideline, 6th ed. (2012), as in the file header.
  42CrMo4:
    E: 210.0e+9
    G: 81.0e+9
    density: 7850.0
    R_m: 1100.0e+6
    R_e: 900.0e+6
    sigma_W: 495.0e+6        # 0.45 * 1100 MPa
    M_sigma: 0.285           # 0.35 * 1.100 - 0.1
    k: 5.0
    N_D: 1.0e+6
    source: >-
      Quenched and tempered steel 42CrMo4 +QT, EN ISO 683-2:2018 (formerly EN 10083-3),
      diameter <= 16 mm: R_e >= 900 MPa, R_m 1100..1300 MPa (minimum used). E, G, density: generic
      steel values of EN 1993-1-1:2005, 3.2.6. sigma_W, M_sigma, k, N_D: FKM guideline, 6th ed.
      (2012), as in the file header.
  EN AW-6082 T6:
    E: 70.0e+9
    G: 27.0e+9
    density: 2700.0
    R_m: 290.0e+6
    R_e: 250.0e+6
    sigma_W: 87.0e+6         # 0.30 * 290 MPa
    M_sigma: 0.25            # 1.0 * 0.290 - 0.04
    k: 5.0
    N_D: 1.0e+6
    source: >-
      Wrought aluminium alloy EN AW-6082 T6, extruded tube, EN 755-2:2016, wall thickness <= 5 mm:
      R_m >= 290 MPa, R_p0.2 >= 250 MPa. E, G, density: EN 1999-1-1:2007, 3.2.5.
      sigma_W, M_sigma, k, N_D: FKM guideline, 6th ed. (2012), as in the file header. Aluminium
      has no true endurance limit; Miner original is unconservative here, consider --miner haibach.
