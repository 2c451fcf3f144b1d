<?xml version="1.0" encoding="UTF-8"?>

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,0.00" convBoundary="0.00,-3000.00,1500.00,0.00" origBoundary="0.00,-3000.00,1500.00,0.00" projParameter="!"/>

    <edge id=":drop_0" function="internal">
        <lane id=":drop_0_0" index="0" speed="13.89" length="2.00" width="3.00" shape="999.00,-4.50 1001.00,-4.50"/>
        <lane id=":drop_0_1" index="1" speed="13.89" length="2.00" width="3.00" shape="999.00,-1.50 1001.00,-1.50"/>
    </edge>
    <edge id=":drop.1_0" function="internal">
        <lane id=":drop.1_0_0" index="0" speed="13.89" length="2.00" width="3.00" shape="999.00,-204.50 1001.00,-204.50"/>
        <lane id=":drop.1_0_1" index="1" speed="13.89" length="2.00" width="3.00" shape="999.00,-201.50 1001.00,-201.50"/>
    </edge>
    <edge id=":drop.10_0" function="internal">
        <lane id=":drop.10_0_0" index="0" speed="13.89" length="2.00" width="3.00" shape="999.00,-2004.50 1001.00,-2004.50"/>
        <lane id=":drop.10_0_1" index="1" speed="13.89" length="2.00" width="3.00" shape="999.00,-2001.50 1001.00,-2001.50"/>
    </edge>
    <edge id=":drop.11_0" function="internal">
        <lane id=":drop.11_0_0" index="0" speed="13.89" length="2.00" width="3.00" shape="999.00,-2204.50 1001.00,-2204.50"/>
        <lane id=":drop.11_0_1" index="1" speed="13.89" length="2.00" width="3.00" shape="999.00,-2201.50 1001.00,-2201.50"/>
    </edge>
    <edge id=":drop.12_0" function="internal">
        <lane id=":drop.12_0_0" index="0" speed="13.89" length="2.00" width="3.00" shape="999.00,-2404.50 1001.00,-2404.50"/>
        <lane id=":drop.12_0_1" index="1" speed="13.89" length="2.00" width="3.00" shape="999.00,-2401.50 1001.00,-2401.50"/>
    </edge>
    <edge id=":drop.13_0" function="internal">
        <lane id=":drop.13_0_0" index="0" speed="13.89" length="2.00" width="3.00" shape="999.00,-2604.50 1001.00,-2604.50"/>
        <lane id=":drop.13_0_1" index="1" speed="13.89" length="2.00" width="3.00" shape="999.00,-2601.50 1001.00,-2601.50"/>
    </edge>
    <edge id=":drop.14_0" function="internal">
        <lane id=":drop.14_0_0" index="0" speed="13.89" length="2.00" width="3.00" shape="999.00,-2804.50 1001.00,-2804.50"/>
        <lane id=":drop.14_0_1" index="1" speed="13.89" length="2.00" width="3.00" shape="999.00,-2801.50 1001.00,-2801.50"/>
    </edge>
    <edge id=":drop.15_0" function="internal">
        <lane id=":drop.15_0_0" index="0" speed="13.89" length="2.00" width="3.00" shape="999.00,-3004.50 1001.00,-3004.50"/>
        <lane id=":drop.15_0_1" index="1" speed="13.89" length="2.00" width="3.00" shape="999.00,-3001.50 1001.00,-3001.50"/>
    </edge>
    <edge id=":drop.2_0" function="internal">
        <lane id=":drop.2_0_0" index="0" speed="13.89" length="2.00" width="3.00" shape="999.00,-404.50 1001.00,-404.50"/>
        <lane id=":drop.2_0_1" index="1" speed="13.89" length="2.00" width="3.00" shape="999.00,-401.50 1001.00,-401.50"/>
    </edge>
    <edge id=":drop.3_0" function="internal">
        <lane id=":drop.3_0_0" index="0" speed="13.89" length="2.00" width="3.00" shape="999.00,-604.50 1001.00,-604.50"/>
        <lane id=":drop.3_0_1" index="1" speed="13.89" length="2.00" width="3.00" shape="999.00,-601.50 1001.00,-601.50"/>
    </edge>
    <edge id=":drop.4_0" function="internal">
        <lane id=":drop.4_0_0" index="0" speed="13.89" length="2.00" width="3.00" shape="999.00,-804.50 1001.00,-804.50"/>
        <lane id=":drop.4_0_1" index="1" speed="13.89" length="2.00" width="3.00" shape="999.00,-801.50 1001.00,-801.50"/>
    </edge>
    <edge id=":drop.5_0" function="internal">
        <lane id=":drop.5_0_0" index="0" speed="13.89" length="2.00" width="3.00" shape="999.00,-1004.50 1001.00,-1004.50"/>
        <lane id=":drop.5_0_1" index="1" speed="13.89" length="2.00" width="3.00" shape="999.00,-1001.50 1001.00,-1001.50"/>
    </edge>
    <edge id=":drop.6_0" function="internal">
        <lane id=":drop.6_0_0" index="0" speed="13.89" length="2.00" width="3.00" shape="999.00,-1204.50 1001.00,-1204.50"/>
        <lane id=":drop.6_0_1" index="1" speed="13.89" length="2.00" width="3.00" shape="999.00,-1201.50 1001.00,-1201.50"/>
    </edge>
    <edge id=":drop.7_0" function="internal">
        <lane id=":drop.7_0_0" index="0" speed="13.89" length="2.00" width="3.00" shape="999.00,-1404.50 1001.00,-1404.50"/>
        <lane id=":drop.7_0_1" index="1" speed="13.89" length="2.00" width="3.00" shape="999.00,-1401.50 1001.00,-1401.50"/>
    </edge>
    <edge id=":drop.8_0" function="internal">
        <lane id=":drop.8_0_0" index="0" speed="13.89" length="2.00" width="3.00" shape="999.00,-1604.50 1001.00,-1604.50"/>
        <lane id=":drop.8_0_1" index="1" speed="13.89" length="2.00" width="3.00" shape="999.00,-1601.50 1001.00,-1601.50"/>
    </edge>
    <edge id=":drop.9_0" function="internal">
        <lane id=":drop.9_0_0" index="0" speed="13.89" length="2.00" width="3.00" shape="999.00,-1804.50 1001.00,-1804.50"/>
        <lane id=":drop.9_0_1" index="1" speed="13.89" length="2.00" width="3.00" shape="999.00,-1801.50 1001.00,-1801.50"/>
    </edge>

    <edge id="approach" from="start" to="drop" priority="-1">
        <lane id="approach_0" index="0" speed="13.89" length="999.00" width="3.00" shape="0.00,-7.50 999.00,-7.50"/>
        <lane id="approach_1" index="1" speed="13.89" length="999.00" width="3.00" shape="0.00,-4.50 999.00,-4.50"/>
        <lane id="approach_2" index="2" speed="13.89" length="999.00" width="3.00" shape="0.00,-1.50 999.00,-1.50"/>
    </edge>
    <edge id="approach.1" from="start.1" to="drop.1" priority="-1">
        <lane id="approach.1_0" index="0" speed="13.89" length="999.00" width="3.00" shape="0.00,-207.50 999.00,-207.50"/>
        <lane id="approach.1_1" index="1" speed="13.89" length="999.00" width="3.00" shape="0.00,-204.50 999.00,-204.50"/>
        <lane id="approach.1_2" index="2" speed="13.89" length="999.00" width="3.00" shape="0.00,-201.50 999.00,-201.50"/>
    </edge>
    <edge id="approach.10" from="start.10" to="drop.10" priority="-1">
        <lane id="approach.10_0" index="0" speed="13.89" length="999.00" width="3.00" shape="0.00,-2007.50 999.00,-2007.50"/>
        <lane id="approach.10_1" index="1" speed="13.89" length="999.00" width="3.00" shape="0.00,-2004.50 999.00,-2004.50"/>
        <lane id="approach.10_2" index="2" speed="13.89" length="999.00" width="3.00" shape="0.00,-2001.50 999.00,-2001.50"/>
    </edge>
    <edge id="approach.11" from="start.11" to="drop.11" priority="-1">
        <lane id="approach.11_0" index="0" speed="13.89" length="999.00" width="3.00" shape="0.00,-2207.50 999.00,-2207.50"/>
        <lane id="approach.11_1" index="1" speed="13.89" length="999.00" width="3.00" shape="0.00,-2204.50 999.00,-2204.50"/>
        <lane id="approach.11_2" index="2" speed="13.89" length="999.00" width="3.00" shape="0.00,-2201.50 999.00,-2201.50"/>
    </edge>
    <edge id="approach.12" from="start.12" to="drop.12" priority="-1">
        <lane id="approach.12_0" index="0" speed="13.89" length="999.00" width="3.00" shape="0.00,-2407.50 999.00,-2407.50"/>
        <lane id="approach.12_1" index="1" speed="13.89" length="999.00" width="3.00" shape="0.00,-2404.50 999.00,-2404.50"/>
        <lane id="approach.12_2" index="2" speed="13.89" length="999.00" width="3.00" shape="0.00,-2401.50 999.00,-2401.50"/>
    </edge>
    <edge id="approach.13" from="start.13" to="drop.13" priority="-1">
        <lane id="approach.13_0" index="0" speed="13.89" length="999.00" width="3.00" shape="0.00,-2607.50 999.00,-2607.50"/>
        <lane id="approach.13_1" index="1" speed="13.89" length="999.00" width="3.00" shape="0.00,-2604.50 999.00,-2604.50"/>
        <lane id="approach.13_2" index="2" speed="13.89" length="999.00" width="3.00" shape="0.00,-2601.50 999.00,-2601.50"/>
    </edge>
    <edge id="approach.14" from="start.14" to="drop.14" priority="-1">
        <lane id="approach.14_0" index="0" speed="13.89" length="999.00" width="3.00" shape="0.00,-2807.50 999.00,-2807.50"/>
        <lane id="approach.14_1" index="1" speed="13.89" length="999.00" width="3.00" shape="0.00,-2804.50 999.00,-2804.50"/>
        <lane id="approach.14_2" index="2" speed="13.89" length="999.00" width="3.00" shape="0.00,-2801.50 999.00,-2801.50"/>
    </edge>
    <edge id="approach.15" from="start.15" to="drop.15" priority="-1">
        <lane id="approach.15_0" index="0" speed="13.89" length="999.00" width="3.00" shape="0.00,-3007.50 999.00,-3007.50"/>
        <lane id="approach.15_1" index="1" speed="13.89" length="999.00" width="3.00" shape="0.00,-3004.50 999.00,-3004.50"/>
        <lane id="approach.15_2" index="2" speed="13.89" length="999.00" width="3.00" shape="0.00,-3001.50 999.00,-3001.50"/>
    </edge>
    <edge id="approach.2" from="start.2" to="drop.2" priority="-1">
        <lane id="approach.2_0" index="0" speed="13.89" length="999.00" width="3.00" shape="0.00,-407.50 999.00,-407.50"/>
        <lane id="approach.2_1" index="1" speed="13.89" length="999.00" width="3.00" shape="0.00,-404.50 999.00,-404.50"/>
        <lane id="approach.2_2" index="2" speed="13.89" length="999.00" width="3.00" shape="0.00,-401.50 999.00,-401.50"/>
    </edge>
    <edge id="approach.3" from="start.3" to="drop.3" priority="-1">
        <lane id="approach.3_0" index="0" speed="13.89" length="999.00" width="3.00" shape="0.00,-607.50 999.00,-607.50"/>
        <lane id="approach.3_1" index="1" speed="13.89" length="999.00" width="3.00" shape="0.00,-604.50 999.00,-604.50"/>
        <lane id="approach.3_2" index="2" speed="13.89" length="999.00" width="3.00" shape="0.00,-601.50 999.00,-601.50"/>
    </edge>
    <edge id="approach.4" from="start.4" to="drop.4" priority="-1">
        <lane id="approach.4_0" index="0" speed="13.89" length="999.00" width="3.00" shape="0.00,-807.50 999.00,-807.50"/>
        <lane id="approach.4_1" index="1" speed="13.89" length="999.00" width="3.00" shape="0.00,-804.50 999.00,-804.50"/>
        <lane id="approach.4_2" index="2" speed="13.89" length="999.00" width="3.00" shape="0.00,-801.50 999.00,-801.50"/>
    </edge>
    <edge id="approach.5" from="start.5" to="drop.5" priority="-1">
        <lane id="approach.5_0" index="0" speed="13.89" length="999.00" width="3.00" shape="0.00,-1007.50 999.00,-1007.50"/>
        <lane id="approach.5_1" index="1" speed="13.89" length="999.00" width="3.00" shape="0.00,-1004.50 999.00,-1004.50"/>
        <lane id="approach.5_2" index="2" speed="13.89" length="999.00" width="3.00" shape="0.00,-1001.50 999.00,-1001.50"/>
    </edge>
    <edge id="approach.6" from="start.6" to="drop.6" priority="-1">
        <lane id="approach.6_0" index="0" speed="13.89" length="999.00" width="3.00" shape="0.00,-1207.50 999.00,-1207.50"/>
        <lane id="approach.6_1" index="1" speed="13.89" length="999.00" width="3.00" shape="0.00,-1204.50 999.00,-1204.50"/>
        <lane id="approach.6_2" index="2" speed="13.89" length="999.00" width="3.00" shape="0.00,-1201.50 999.00,-1201.50"/>
    </edge>
    <edge id="approach.7" from="start.7" to="drop.7" priority="-1">
        <lane id="approach.7_0" index="0" speed="13.89" length="999.00" width="3.00" shape="0.00,-1407.50 999.00,-1407.50"/>
        <lane id="approach.7_1" index="1" speed="13.89" length="999.00" width="3.00" shape="0.00,-1404.50 999.00,-1404.50"/>
        <lane id="approach.7_2" index="2" speed="13.89" length="999.00" width="3.00" shape="0.00,-1401.50 999.00,-1401.50"/>
    </edge>
    <edge id="approach.8" from="start.8" to="drop.8" priority="-1">
        <lane id="approach.8_0" index="0" speed="13.89" length="999.00" width="3.00" shape="0.00,-1607.50 999.00,-1607.50"/>
        <lane id="approach.8_1" index="1" speed="13.89" length="999.00" width="3.00" shape="0.00,-1604.50 999.00,-1604.50"/>
        <lane id="approach.8_2" index="2" speed="13.89" length="999.00" width="3.00" shape="0.00,-1601.50 999.00,-1601.50"/>
    </edge>
    <edge id="approach.9" from="start.9" to="drop.9" priority="-1">
        <lane id="approach.9_0" index="0" speed="13.89" length="999.00" width="3.00" shape="0.00,-1807.50 999.00,-1807.50"/>
        <lane id="approach.9_1" index="1" speed="13.89" length="999.00" width="3.00" shape="0.00,-1804.50 999.00,-1804.50"/>
        <lane id="approach.9_2" index="2" speed="13.89" length="999.00" width="3.00" shape="0.00,-1801.50 999.00,-1801.50"/>
    </edge>
    <edge id="exit" from="drop" to="end" priority="-1">
        <lane id="exit_0" index="0" speed="13.89" length="499.00" width="3.00" shape="1001.00,-4.50 1500.00,-4.50"/>
        <lane id="exit_1" index="1" speed="13.89" length="499.00" width="3.00" shape="1001.00,-1.50 1500.00,-1.50"/>
    </edge>
    <edge id="exit.1" from="drop.1" to="end.1" priority="-1">
        <lane id="exit.1_0" index="0" speed="13.89" length="499.00" width="3.00" shape="1001.00,-204.50 1500.00,-204.50"/>
        <lane id="exit.1_1" index="1" speed="13.89" length="499.00" width="3.00" shape="1001.00,-201.50 1500.00,-201.50"/>
    </edge>
    <edge id="exit.10" from="drop.10" to="end.10" priority="-1">
        <lane id="exit.10_0" index="0" speed="13.89" length="499.00" width="3.00" shape="1001.00,-2004.50 1500.00,-2004.50"/>
        <lane id="exit.10_1" index="1" speed="13.89" length="499.00" width="3.00" shape="1001.00,-2001.50 1500.00,-2001.50"/>
    </edge>
    <edge id="exit.11" from="drop.11" to="end.11" priority="-1">
        <lane id="exit.11_0" index="0" speed="13.89" length="499.00" width="3.00" shape="1001.00,-2204.50 1500.00,-2204.50"/>
        <lane id="exit.11_1" index="1" speed="13.89" length="499.00" width="3.00" shape="1001.00,-2201.50 1500.00,-2201.50"/>
    </edge>
    <edge id="exit.12" from="drop.12" to="end.12" priority="-1">
        <lane id="exit.12_0" index="0" speed="13.89" length="499.00" width="3.00" shape="1001.00,-2404.50 1500.00,-2404.50"/>
        <lane id="exit.12_1" index="1" speed="13.89" length="499.00" width="3.00" shape="1001.00,-2401.50 1500.00,-2401.50"/>
    </edge>
    <edge id="exit.13" from="drop.13" to="end.13" priority="-1">
        <lane id="exit.13_0" index="0" speed="13.89" length="499.00" width="3.00" shape="1001.00,-2604.50 1500.00,-2604.50"/>
        <lane id="exit.13_1" index="1" speed="13.89" length="499.00" width="3.00" shape="1001.00,-2601.50 1500.00,-2601.50"/>
    </edge>
    <edge id="exit.14" from="drop.14" to="end.14" priority="-1">
        <lane id="exit.14_0" index="0" speed="13.89" length="499.00" width="3.00" shape="1001.00,-2804.50 1500.00,-2804.50"/>
        <lane id="exit.14_1" index="1" speed="13.89" length="499.00" width="3.00" shape="1001.00,-2801.50 1500.00,-2801.50"/>
    </edge>
    <edge id="exit.15" from="drop.15" to="end.15" priority="-1">
        <lane id="exit.15_0" index="0" speed="13.89" length="499.00" width="3.00" shape="1001.00,-3004.50 1500.00,-3004.50"/>
        <lane id="exit.15_1" index="1" speed="13.89" length="499.00" width="3.00" shape="1001.00,-3001.50 1500.00,-3001.50"/>
    </edge>
    <edge id="exit.2" from="drop.2" to="end.2" priority="-1">
        <lane id="exit.2_0" index="0" speed="13.89" length="499.00" width="3.00" shape="1001.00,-404.50 1500.00,-404.50"/>
        <lane id="exit.2_1" index="1" speed="13.89" length="499.00" width="3.00" shape="1001.00,-401.50 1500.00,-401.50"/>
    </edge>
    <edge id="exit.3" from="drop.3" to="end.3" priority="-1">
        <lane id="exit.3_0" index="0" speed="13.89" length="499.00" width="3.00" shape="1001.00,-604.50 1500.00,-604.50"/>
        <lane id="exit.3_1" index="1" speed="13.89" length="499.00" width="3.00" shape="1001.00,-601.50 1500.00,-601.50"/>
    </edge>
    <edge id="exit.4" from="drop.4" to="end.4" priority="-1">
        <lane id="exit.4_0" index="0" speed="13.89" length="499.00" width="3.00" shape="1001.00,-804.50 1500.00,-804.50"/>
        <lane id="exit.4_1" index="1" speed="13.89" length="499.00" width="3.00" shape="1001.00,-801.50 1500.00,-801.50"/>
    </edge>
    <edge id="exit.5" from="drop.5" to="end.5" priority="-1">
        <lane id="exit.5_0" index="0" speed="13.89" length="499.00" width="3.00" shape="1001.00,-1004.50 1500.00,-1004.50"/>
        <lane id="exit.5_1" index="1" speed="13.89" length="499.00" width="3.00" shape="1001.00,-1001.50 1500.00,-1001.50"/>
    </edge>
    <edge id="exit.6" from="drop.6" to="end.6" priority="-1">
        <lane id="exit.6_0" index="0" speed="13.89" length="499.00" width="3.00" shape="1001.00,-1204.50 1500.00,-1204.50"/>
        <lane id="exit.6_1" index="1" speed="13.89" length="499.00" width="3.00" shape="1001.00,-1201.50 1500.00,-1201.50"/>
    </edge>
    <edge id="exit.7" from="drop.7" to="end.7" priority="-1">
        <lane id="exit.7_0" index="0" speed="13.89" length="499.00" width="3.00" shape="1001.00,-1404.50 1500.00,-1404.50"/>
        <lane id="exit.7_1" index="1" speed="13.89" length="499.00" width="3.00" shape="1001.00,-1401.50 1500.00,-1401.50"/>
    </edge>
    <edge id="exit.8" from="drop.8" to="end.8" priority="-1">
        <lane id="exit.8_0" index="0" speed="13.89" length="499.00" width="3.00" shape="1001.00,-1604.50 1500.00,-1604.50"/>
        <lane id="exit.8_1" index="1" speed="13.89" length="499.00" width="3.00" shape="1001.00,-1601.50 1500.00,-1601.50"/>
    </edge>
    <edge id="exit.9" from="drop.9" to="end.9" priority="-1">
        <lane id="exit.9_0" index="0" speed="13.89" length="499.00" width="3.00" shape="1001.00,-1804.50 1500.00,-1804.50"/>
        <lane id="exit.9_1" index="1" speed="13.89" length="499.00" width="3.00" shape="1001.00,-1801.50 1500.00,-1801.50"/>
    </edge>

    <junction id="drop" type="priority" x="1000.00" y="0.00" incLanes="approach_0 approach_1 approach_2" intLanes=":drop_0_0 :drop_0_1" shape="1001.00,0.00 1001.00,-6.00 999.00,-9.00 999.00,0.00" radius="1.00">
        <request index="0" response="00" foes="00" cont="0"/>
        <request index="1" response="00" foes="00" cont="0"/>
    </junction>
    <junction id="drop.1" type="priority" x="1000.00" y="-200.00" incLanes="approach.1_0 approach.1_1 approach.1_2" intLanes=":drop.1_0_0 :drop.1_0_1" shape="1001.00,-200.00 1001.00,-206.00 999.00,-209.00 999.00,-200.00" radius="1.00">
        <request index="0" response="00" foes="00" cont="0"/>
        <request index="1" response="00" foes="00" cont="0"/>
    </junction>
    <junction id="drop.10" type="priority" x="1000.00" y="-2000.00" incLanes="approach.10_0 approach.10_1 approach.10_2" intLanes=":drop.10_0_0 :drop.10_0_1" shape="1001.00,-2000.00 1001.00,-2006.00 999.00,-2009.00 999.00,-2000.00" radius="1.00">
        <request index="0" response="00" foes="00" cont="0"/>
        <request index="1" response="00" foes="00" cont="0"/>
    </junction>
    <junction id="drop.11" type="priority" x="1000.00" y="-2200.00" incLanes="approach.11_0 approach.11_1 approach.11_2" intLanes=":drop.11_0_0 :drop.11_0_1" shape="1001.00,-2200.00 1001.00,-2206.00 999.00,-2209.00 999.00,-2200.00" radius="1.00">
        <request index="0" response="00" foes="00" cont="0"/>
        <request index="1" response="00" foes="00" cont="0"/>
    </junction>
    <junction id="drop.12" type="priority" x="1000.00" y="-2400.00" incLanes="approach.12_0 approach.12_1 approach.12_2" intLanes=":drop.12_0_0 :drop.12_0_1" shape="1001.00,-2400.00 1001.00,-2406.00 999.00,-2409.00 999.00,-2400.00" radius="1.00">
        <request index="0" response="00" foes="00" cont="0"/>
        <request index="1" response="00" foes="00" cont="0"/>
    </junction>
    <junction id="drop.13" type="priority" x="1000.00" y="-2600.00" incLanes="approach.13_0 approach.13_1 approach.13_2" intLanes=":drop.13_0_0 :drop.13_0_1" shape="1001.00,-2600.00 1001.00,-2606.00 999.00,-2609.00 999.00,-2600.00" radius="1.00">
        <request index="0" response="00" foes="00" cont="0"/>
        <request index="1" response="00" foes="00" cont="0"/>
    </junction>
    <junction id="drop.14" type="priority" x="1000.00" y="-2800.00" incLanes="approach.14_0 approach.14_1 approach.14_2" intLanes=":drop.14_0_0 :drop.14_0_1" shape="1001.00,-2800.00 1001.00,-2806.00 999.00,-2809.00 999.00,-2800.00" radius="1.00">
        <request index="0" response="00" foes="00" cont="0"/>
        <request index="1" response="00" foes="00" cont="0"/>
    </junction>
    <junction id="drop.15" type="priority" x="1000.00" y="-3000.00" incLanes="approach.15_0 approach.15_1 approach.15_2" intLanes=":drop.15_0_0 :drop.15_0_1" shape="1001.00,-3000.00 1001.00,-3006.00 999.00,-3009.00 999.00,-3000.00" radius="1.00">
        <request index="0" response="00" foes="00" cont="0"/>
        <request index="1" response="00" foes="00" cont="0"/>
    </junction>
    <junction id="drop.2" type="priority" x="1000.00" y="-400.00" incLanes="approach.2_0 approach.2_1 approach.2_2" intLanes=":drop.2_0_0 :drop.2_0_1" shape="1001.00,-400.00 1001.00,-406.00 999.00,-409.00 999.00,-400.00" radius="1.00">
        <request index="0" response="00" foes="00" cont="0"/>
        <request index="1" response="00" foes="00" cont="0"/>
    </junction>
    <junction id="drop.3" type="priority" x="1000.00" y="-600.00" incLanes="approach.3_0 approach.3_1 approach.3_2" intLanes=":drop.3_0_0 :drop.3_0_1" shape="1001.00,-600.00 1001.00,-606.00 999.00,-609.00 999.00,-600.00" radius="1.00">
        <request index="0" response="00" foes="00" cont="0"/>
        <request index="1" response="00" foes="00" cont="0"/>
    </junction>
    <junction id="drop.4" type="priority" x="1000.00" y="-800.00" incLanes="approach.4_0 approach.4_1 approach.4_2" intLanes=":drop.4_0_0 :drop.4_0_1" shape="1001.00,-800.00 1001.00,-806.00 999.00,-809.00 999.00,-800.00" radius="1.00">
        <request index="0" response="00" foes="00" cont="0"/>
        <request index="1" response="00" foes="00" cont="0"/>
    </junction>
    <junction id="drop.5" type="priority" x="1000.00" y="-1000.00" incLanes="approach.5_0 approach.5_1 approach.5_2" intLanes=":drop.5_0_0 :drop.5_0_1" shape="1001.00,-1000.00 1001.00,-1006.00 999.00,-1009.00 999.00,-1000.00" radius="1.00">
        <request index="0" response="00" foes="00" cont="0"/>
        <request index="1" response="00" foes="00" cont="0"/>
    </junction>
    <junction id="drop.6" type="priority" x="1000.00" y="-1200.00" incLanes="approach.6_0 approach.6_1 approach.6_2" intLanes=":drop.6_0_0 :drop.6_0_1" shape="1001.00,-1200.00 1001.00,-1206.00 999.00,-1209.00 999.00,-1200.00" radius="1.00">
        <request index="0" response="00" foes="00" cont="0"/>
        <request index="1" response="00" foes="00" cont="0"/>
    </junction>
    <junction id="drop.7" type="priority" x="1000.00" y="-1400.00" incLanes="approach.7_0 approach.7_1 approach.7_2" intLanes=":drop.7_0_0 :drop.7_0_1" shape="1001.00,-1400.00 1001.00,-1406.00 999.00,-1409.00 999.00,-1400.00" radius="1.00">
        <request index="0" response="00" foes="00" cont="0"/>
        <request index="1" response="00" foes="00" cont="0"/>
    </junction>
    <junction id="drop.8" type="priority" x="1000.00" y="-1600.00" incLanes="approach.8_0 approach.8_1 approach.8_2" intLanes=":drop.8_0_0 :drop.8_0_1" shape="1001.00,-1600.00 1001.00,-1606.00 999.00,-1609.00 999.00,-1600.00" radius="1.00">
        <request index="0" response="00" foes="00" cont="0"/>
        <request index="1" response="00" foes="00" cont="0"/>
    </junction>
    <junction id="drop.9" type="priority" x="1000.00" y="-1800.00" incLanes="approach.9_0 approach.9_1 approach.9_2" intLanes=":drop.9_0_0 :drop.9_0_1" shape="1001.00,-1800.00 1001.00,-1806.00 999.00,-1809.00 999.00,-1800.00" radius="1.00">
        <request index="0" response="00" foes="00" cont="0"/>
        <request index="1" response="00" foes="00" cont="0"/>
    </junction>
    <junction id="end" type="dead_end" x="1500.00" y="0.00" incLanes="exit_0 exit_1" intLanes="" shape="1500.00,-6.00 1500.00,0.00"/>
    <junction id="end.1" type="dead_end" x="1500.00" y="-200.00" incLanes="exit.1_0 exit.1_1" intLanes="" shape="1500.00,-206.00 1500.00,-200.00"/>
    <junction id="end.10" type="dead_end" x="1500.00" y="-2000.00" incLanes="exit.10_0 exit.10_1" intLanes="" shape="1500.00,-2006.00 1500.00,-2000.00"/>
    <junction id="end.11" type="dead_end" x="1500.00" y="-2200.00" incLanes="exit.11_0 exit.11_1" intLanes="" shape="1500.00,-2206.00 1500.00,-2200.00"/>
    <junction id="end.12" type="dead_end" x="1500.00" y="-2400.00" incLanes="exit.12_0 exit.12_1" intLanes="" shape="1500.00,-2406.00 1500.00,-2400.00"/>
    <junction id="end.13" type="dead_end" x="1500.00" y="-2600.00" incLanes="exit.13_0 exit.13_1" intLanes="" shape="1500.00,-2606.00 1500.00,-2600.00"/>
    <junction id="end.14" type="dead_end" x="1500.00" y="-2800.00" incLanes="exit.14_0 exit.14_1" intLanes="" shape="1500.00,-2806.00 1500.00,-2800.00"/>
    <junction id="end.15" type="dead_end" x="1500.00" y="-3000.00" incLanes="exit.15_0 exit.15_1" intLanes="" shape="1500.00,-3006.00 1500.00,-3000.00"/>
    <junction id="end.2" type="dead_end" x="1500.00" y="-400.00" incLanes="exit.2_0 exit.2_1" intLanes="" shape="1500.00,-406.00 1500.00,-400.00"/>
    <junction id="end.3" type="dead_end" x="1500.00" y="-600.00" incLanes="exit.3_0 exit.3_1" intLanes="" shape="1500.00,-606.00 1500.00,-600.00"/>
    <junction id="end.4" type="dead_end" x="1500.00" y="-800.00" incLanes="exit.4_0 exit.4_1" intLanes="" shape="1500.00,-806.00 1500.00,-800.00"/>
    <junction id="end.5" type="dead_end" x="1500.00" y="-1000.00" incLanes="exit.5_0 exit.5_1" intLanes="" shape="1500.00,-1006.00 1500.00,-1000.00"/>
    <junction id="end.6" type="dead_end" x="1500.00" y="-1200.00" incLanes="exit.6_0 exit.6_1" intLanes="" shape="1500.00,-1206.00 1500.00,-1200.00"/>
    <junction id="end.7" type="dead_end" x="1500.00" y="-1400.00" incLanes="exit.7_0 exit.7_1" intLanes="" shape="1500.00,-1406.00 1500.00,-1400.00"/>
    <junction id="end.8" type="dead_end" x="1500.00" y="-1600.00" incLanes="exit.8_0 exit.8_1" intLanes="" shape="1500.00,-1606.00 1500.00,-1600.00"/>
    <junction id="end.9" type="dead_end" x="1500.00" y="-1800.00" incLanes="exit.9_0 exit.9_1" intLanes="" shape="1500.00,-1806.00 1500.00,-1800.00"/>
    <junction id="start" type="dead_end" x="0.00" y="0.00" incLanes="" intLanes="" shape="0.00,0.00 0.00,-9.00"/>
    <junction id="start.1" type="dead_end" x="0.00" y="-200.00" incLanes="" intLanes="" shape="0.00,-200.00 0.00,-209.00"/>
    <junction id="start.10" type="dead_end" x="0.00" y="-2000.00" incLanes="" intLanes="" shape="0.00,-2000.00 0.00,-2009.00"/>
    <junction id="start.11" type="dead_end" x="0.00" y="-2200.00" incLanes="" intLanes="" shape="0.00,-2200.00 0.00,-2209.00"/>
    <junction id="start.12" type="dead_end" x="0.00" y="-2400.00" incLanes="" intLanes="" shape="0.00,-2400.00 0.00,-2409.00"/>
    <junction id="start.13" type="dead_end" x="0.00" y="-2600.00" incLanes="" intLanes="" shape="0.00,-2600.00 0.00,-2609.00"/>
    <junction id="start.14" type="dead_end" x="0.00" y="-2800.00" incLanes="" intLanes="" shape="0.00,-2800.00 0.00,-2809.00"/>
    <junction id="start.15" type="dead_end" x="0.00" y="-3000.00" incLanes="" intLanes="" shape="0.00,-3000.00 0.00,-3009.00"/>
    <junction id="start.2" type="dead_end" x="0.00" y="-400.00" incLanes="" intLanes="" shape="0.00,-400.00 0.00,-409.00"/>
    <junction id="start.3" type="dead_end" x="0.00" y="-600.00" incLanes="" intLanes="" shape="0.00,-600.00 0.00,-609.00"/>
    <junction id="start.4" type="dead_end" x="0.00" y="-800.00" incLanes="" intLanes="" shape="0.00,-800.00 0.00,-809.00"/>
    <junction id="start.5" type="dead_end" x="0.00" y="-1000.00" incLanes="" intLanes="" shape="0.00,-1000.00 0.00,-1009.00"/>
    <junction id="start.6" type="dead_end" x="0.00" y="-1200.00" incLanes="" intLanes="" shape="0.00,-1200.00 0.00,-1209.00"/>
    <junction id="start.7" type="dead_end" x="0.00" y="-1400.00" incLanes="" intLanes="" shape="0.00,-1400.00 0.00,-1409.00"/>
    <junction id="start.8" type="dead_end" x="0.00" y="-1600.00" incLanes="" intLanes="" shape="0.00,-1600.00 0.00,-1609.00"/>
    <junction id="start.9" type="dead_end" x="0.00" y="-1800.00" incLanes="" intLanes="" shape="0.00,-1800.00 0.00,-1809.00"/>

    <connection from="approach" to="exit" fromLane="1" toLane="0" via=":drop_0_0" dir="s" state="M"/>
    <connection from="approach" to="exit" fromLane="2" toLane="1" via=":drop_0_1" dir="s" state="M"/>
    <connection from="approach.1" to="exit.1" fromLane="1" toLane="0" via=":drop.1_0_0" dir="s" state="M"/>
    <connection from="approach.1" to="exit.1" fromLane="2" toLane="1" via=":drop.1_0_1" dir="s" state="M"/>
    <connection from="approach.10" to="exit.10" fromLane="1" toLane="0" via=":drop.10_0_0" dir="s" state="M"/>
    <connection from="approach.10" to="exit.10" fromLane="2" toLane="1" via=":drop.10_0_1" dir="s" state="M"/>
    <connection from="approach.11" to="exit.11" fromLane="1" toLane="0" via=":drop.11_0_0" dir="s" state="M"/>
    <connection from="approach.11" to="exit.11" fromLane="2" toLane="1" via=":drop.11_0_1" dir="s" state="M"/>
    <connection from="approach.12" to="exit.12" fromLane="1" toLane="0" via=":drop.12_0_0" dir="s" state="M"/>
    <connection from="approach.12" to="exit.12" fromLane="2" toLane="1" via=":drop.12_0_1" dir="s" state="M"/>
    <connection from="approach.13" to="exit.13" fromLane="1" toLane="0" via=":drop.13_0_0" dir="s" state="M"/>
    <connection from="approach.13" to="exit.13" fromLane="2" toLane="1" via=":drop.13_0_1" dir="s" state="M"/>
    <connection from="approach.14" to="exit.14" fromLane="1" toLane="0" via=":drop.14_0_0" dir="s" state="M"/>
    <connection from="approach.14" to="exit.14" fromLane="2" toLane="1" via=":drop.14_0_1" dir="s" state="M"/>
    <connection from="approach.15" to="exit.15" fromLane="1" toLane="0" via=":drop.15_0_0" dir="s" state="M"/>
    <connection from="approach.15" to="exit.15" fromLane="2" toLane="1" via=":drop.15_0_1" dir="s" state="M"/>
    <connection from="approach.2" to="exit.2" fromLane="1" toLane="0" via=":drop.2_0_0" dir="s" state="M"/>
    <connection from="approach.2" to="exit.2" fromLane="2" toLane="1" via=":drop.2_0_1" dir="s" state="M"/>
    <connection from="approach.3" to="exit.3" fromLane="1" toLane="0" via=":drop.3_0_0" dir="s" state="M"/>
    <connection from="approach.3" to="exit.3" fromLane="2" toLane="1" via=":drop.3_0_1" dir="s" state="M"/>
    <connection from="approach.4" to="exit.4" fromLane="1" toLane="0" via=":drop.4_0_0" dir="s" state="M"/>
    <connection from="approach.4" to="exit.4" fromLane="2" toLane="1" via=":drop.4_0_1" dir="s" state="M"/>
    <connection from="approach.5" to="exit.5" fromLane="1" toLane="0" via=":drop.5_0_0" dir="s" state="M"/>
    <connection from="approach.5" to="exit.5" fromLane="2" toLane="1" via=":drop.5_0_1" dir="s" state="M"/>
    <connection from="approach.6" to="exit.6" fromLane="1" toLane="0" via=":drop.6_0_0" dir="s" state="M"/>
    <connection from="approach.6" to="exit.6" fromLane="2" toLane="1" via=":drop.6_0_1" dir="s" state="M"/>
    <connection from="approach.7" to="exit.7" fromLane="1" toLane="0" via=":drop.7_0_0" dir="s" state="M"/>
    <connection from="approach.7" to="exit.7" fromLane="2" toLane="1" via=":drop.7_0_1" dir="s" state="M"/>
    <connection from="approach.8" to="exit.8" fromLane="1" toLane="0" via=":drop.8_0_0" dir="s" state="M"/>
    <connection from="approach.8" to="exit.8" fromLane="2" toLane="1" via=":drop.8_0_1" dir="s" state="M"/>
    <connection from="approach.9" to="exit.9" fromLane="1" toLane="0" via=":drop.9_0_0" dir="s" state="M"/>
    <connection from="approach.9" to="exit.9" fromLane="2" toLane="1" via=":drop.9_0_1" dir="s" state="M"/>

    <connection from=":drop_0" to="exit" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":drop_0" to="exit" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":drop.1_0" to="exit.1" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":drop.1_0" to="exit.1" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":drop.10_0" to="exit.10" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":drop.10_0" to="exit.10" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":drop.11_0" to="exit.11" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":drop.11_0" to="exit.11" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":drop.12_0" to="exit.12" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":drop.12_0" to="exit.12" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":drop.13_0" to="exit.13" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":drop.13_0" to="exit.13" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":drop.14_0" to="exit.14" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":drop.14_0" to="exit.14" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":drop.15_0" to="exit.15" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":drop.15_0" to="exit.15" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":drop.2_0" to="exit.2" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":drop.2_0" to="exit.2" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":drop.3_0" to="exit.3" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":drop.3_0" to="exit.3" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":drop.4_0" to="exit.4" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":drop.4_0" to="exit.4" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":drop.5_0" to="exit.5" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":drop.5_0" to="exit.5" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":drop.6_0" to="exit.6" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":drop.6_0" to="exit.6" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":drop.7_0" to="exit.7" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":drop.7_0" to="exit.7" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":drop.8_0" to="exit.8" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":drop.8_0" to="exit.8" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":drop.9_0" to="exit.9" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":drop.9_0" to="exit.9" fromLane="1" toLane="1" dir="s" state="M"/>

</net>
