<?xml version="1.0"?>
<!--
  Doorstep quadcopter motor: a 560 Kv brushless DC outrunner (2216 class) on a 4S pack.
  JSBSim's brushless_dc_motor: current = (V - rpm / Kv) / R, torque = (current - no-load current) / Kv,
  V = maxvolts * throttle (the ESC is an ideal voltage source).
  With the Doorstep propeller this gives about 7.4 N of static thrust at throttle 0.91 and a thrust
  time constant of about 35 ms around hover (a 3.0 -> 4.5 N step reaches 63 % in 35 ms).
-->
<brushless_dc_motor name="Doorstep BLDC 560 Kv">
  <velocityconstant> 560 </velocityconstant>       <!-- rpm per volt -->
  <coilresistance unit="OHMS"> 0.12 </coilresistance>
  <noloadcurrent unit="AMPERES"> 0.5 </noloadcurrent>
  <maxvolts unit="VOLTS"> 14.8 </maxvolts>
</brushless_dc_motor>
