<?xml version="1.0" encoding="utf-8"?>
<!-- corpus: a shapegroup instanced twice. -->
<scene version="3.0.0">
    <sensor type="perspective">
        <float name="fov" value="45"/>
        <transform name="to_world"><lookat origin="0, 1.6, 3.2" target="0, 0.3, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="4"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="16"/><integer name="height" value="16"/>
        </film>
    </sensor>
    <shape type="rectangle">
        <transform name="to_world"><scale value="2"/><rotate x="1" angle="-90"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.6, 0.55, 0.5"/></bsdf>
    </shape>
    <emitter type="point" id="light">
        <point name="position" x="0.6" y="2.2" z="1.2"/>
        <rgb name="intensity" value="6"/>
    </emitter>
    <shape type="shapegroup" id="group">
        <shape type="sphere"><float name="radius" value="0.3"/><bsdf type="plastic"/></shape>
        <shape type="cube"><transform name="to_world"><scale value="0.15"/><translate y="0.4"/></transform></shape>
    </shape>
    <shape type="instance"><ref id="group"/><transform name="to_world"><translate x="-0.5" y="0.3"/></transform></shape>
    <shape type="instance"><ref id="group"/><transform name="to_world"><rotate y="1" angle="45"/><translate x="0.5" y="0.3"/></transform></shape>
</scene>
