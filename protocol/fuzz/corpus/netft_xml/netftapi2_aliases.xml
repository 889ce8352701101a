<?xml version="1.0" encoding="utf-8"?>
<netft>
  <prodname>Net F/T Nano25</prodname>
  <setcfgsel>0</setcfgsel>
  <cfgnam>Config #1</cfgnam>
  <cfgcalsel>0</cfgcalsel>
  <cfgcpf>1000000</cfgcpf>
  <cfgcpt>1000000</cfgcpt>
  <scfgfu>kgf</scfgfu>
  <scfgtu>Nmm</scfgtu>
  <cfgmr>250;250;1000;6;6;6</cfgmr>
  <comrdtrate>7000</comrdtrate>
  <setbias>0;-12;5;0;0;1</setbias>
</netft>
