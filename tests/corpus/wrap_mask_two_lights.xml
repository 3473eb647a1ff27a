<?xml version="1.0" encoding="utf-8"?>
<!-- corpus: the masked sphere under two point lights, sky behind it: the local check is a z-test, against Mitsuba direct. -->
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
    <shape type="sphere">
        <point name="center" x="0" y="0.45" z="0"/>
        <float name="radius" value="0.45"/>
        <bsdf type="mask">
            <texture name="opacity" type="checkerboard"><float name="color0" value="0.2"/><float name="color1" value="1"/>
                <transform name="to_uv"><scale value="4"/></transform></texture>
            <bsdf type="twosided">
                <bsdf type="diffuse"><rgb name="reflectance" value="0.7, 0.6, 0.2"/></bsdf>
            </bsdf>
        </bsdf>
    </shape>
    <emitter type="point" id="fill">
        <point name="position" x="-1" y="2" z="1"/>
        <rgb name="intensity" value="3"/>
    </emitter>
</scene>
