<?xml version="1.0" encoding="UTF-8"?>

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,0.00" convBoundary="0.00,0.00,1500.00,0.00" origBoundary="0.00,0.00,1500.00,0.00" projParameter="!"/>

    <edge id=":drop_0" function="internal">
        <lane id=":drop_0_0" index="0" speed="13.89" length="2.00" width="3.00" shape="999.00,-4.50 1001.00,-4.50"/>
        <lane id=":drop_0_1" index="1" speed="13.89" length="2.00" width="3.00" shape="999.00,-1.50 1001.00,-1.50"/>
    </edge>

    <edge id="approach" from="start" to="drop" priority="-1">
        <lane id="approach_0" index="0" speed="13.89" length="999.00" width="3.00" shape="0.00,-7.50 999.00,-7.50"/>
        <lane id="approach_1" index="1" speed="13.89" length="999.00" width="3.00" shape="0.00,-4.50 999.00,-4.50"/>
        <lane id="approach_2" index="2" speed="13.89" length="999.00" width="3.00" shape="0.00,-1.50 999.00,-1.50"/>
    </edge>
    <edge id="exit" from="drop" to="end" priority="-1">
        <lane id="exit_0" index="0" speed="13.89" length="499.00" width="3.00" shape="1001.00,-4.50 1500.00,-4.50"/>
        <lane id="exit_1" index="1" speed="13.89" length="499.00" width="3.00" shape="1001.00,-1.50 1500.00,-1.50"/>
    </edge>

    <junction id="drop" type="priority" x="1000.00" y="0.00" incLanes="approach_0 approach_1 approach_2" intLanes=":drop_0_0 :drop_0_1" shape="1001.00,0.00 1001.00,-6.00 999.00,-9.00 999.00,0.00" radius="1.00">
        <request index="0" response="00" foes="00" cont="0"/>
        <request index="1" response="00" foes="00" cont="0"/>
    </junction>
    <junction id="end" type="dead_end" x="1500.00" y="0.00" incLanes="exit_0 exit_1" intLanes="" shape="1500.00,-6.00 1500.00,0.00"/>
    <junction id="start" type="dead_end" x="0.00" y="0.00" incLanes="" intLanes="" shape="0.00,0.00 0.00,-9.00"/>

    <connection from="approach" to="exit" fromLane="1" toLane="0" via=":drop_0_0" dir="s" state="M"/>
    <connection from="approach" to="exit" fromLane="2" toLane="1" via=":drop_0_1" dir="s" state="M"/>

    <connection from=":drop_0" to="exit" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":drop_0" to="exit" fromLane="1" toLane="1" dir="s" state="M"/>

</net>
