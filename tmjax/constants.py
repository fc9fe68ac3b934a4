"""Physical constants of the 1978 model, in SI, with their provenance.

Values marked "report code" are DATA statements or defaults of the report's FORTRAN
program (Appendix E listing, Appendix D manual); they are kept for reproduction even where
they differ from modern standards (docs/model.md §units-constants).
"""

from .units import FOOT, POUND_MASS

#: Earth's rotation rate of the report code (OMEGAE = 7.2722052e-5 rad/s, TORNAD DATA, i.e.
#: 2*pi/86400, the *solar* day; the sidereal value is 7.2921e-5). [rad/s]
OMEGA_EARTH = 7.2722052e-5

#: Default air density of the report code, RHOLF3 = 8.07223e-2 lbm/ft^3 (dry air at
#: 0 degC, 1 atm; the manual, Appendix D card i, calls it "sea-level standard"). [kg/m^3]
RHO_AIR_REPORT = 8.07223e-2 * POUND_MASS / FOOT**3

#: Standard gravity, g0 = 32.174 ft/s^2 (the code's G0MPH2 value is illegible). [m/s^2]
G0 = 9.80665

#: Default latitude [deg]. The report never states the latitude of any run (it is the
#: input LATDEG of Appendix D card e, without default). 35 deg reproduces the report's
#: statement "u = v = V/2 at z ~ 1.3 ft" (Section I-B, Fig. 1-2; z(u = v) = 1.28 ft, 34 deg
#: gives 1.30 ft) and the car 3-DOF runs 4-9 of Table 4-11 to <= 0.5 % in speed
#: (docs/model.md §latitude; tests/test_wind_field.py, validation/NOTES.md).
DEFAULT_LATITUDE_DEG = 35.0

#: Default eddy-viscosity parameters (Section II-B-1: "values of 1, 3.5 and 270 ... are
#: provided in the computer program if no values are input").
DEFAULT_NU0 = 1.0 * FOOT**2  # nu_0 = 1 ft^2/s  [m^2/s]
DEFAULT_ALPHA = 3.5 * FOOT  # alpha = 3.5 ft    [m]
DEFAULT_BETA = 270.0 * FOOT  # beta = 270 ft     [m]
