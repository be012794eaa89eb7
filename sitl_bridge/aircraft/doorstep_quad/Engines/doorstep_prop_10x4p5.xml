<?xml version="1.0"?>
<!--
  Doorstep quadcopter propeller: 10 x 4.5 in, two blades, fixed pitch.
  Coefficients: a smooth quadratic fit of the usual shape of small fixed-pitch propellers,
  CT(J) = 0.105 - 0.04 J - 0.18 J^2 and CP(J) = 0.042 - 0.005 J - 0.06 J^2 for 0 <= J <= 0.7
  (J = axial airspeed / (rev/s * diameter)); held near the static values for J < 0 (descent).
  ixx is the spinning inertia of the prop and the motor bell together (8e-5 kg m^2).
-->
<propeller name="Doorstep prop 10x4.5" version="1.1">
  <ixx unit="KG*M2"> 8.0e-05 </ixx>
  <diameter unit="IN"> 10.0 </diameter>
  <numblades> 2 </numblades>
  <constspeed> 0 </constspeed>

  <table name="C_THRUST" type="internal">
    <tableData>
      -0.50  0.1050
      -0.20  0.1050
       0.00  0.1050
       0.10  0.0992
       0.20  0.0898
       0.30  0.0768
       0.40  0.0602
       0.50  0.0400
       0.60  0.0162
       0.70 -0.0112
    </tableData>
  </table>

  <table name="C_POWER" type="internal">
    <tableData>
      -0.50  0.0420
      -0.20  0.0420
       0.00  0.0420
       0.10  0.0409
       0.20  0.0386
       0.30  0.0351
       0.40  0.0304
       0.50  0.0245
       0.60  0.0174
       0.70  0.0091
    </tableData>
  </table>
</propeller>
