<?xml version="1.0" encoding="utf-8"?>
<!-- corpus: a mesh_attribute texture (per-vertex colours of assets/quad.ply). -->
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
    <shape type="ply"><string name="filename" value="assets/quad.ply"/>
        <transform name="to_world"><scale value="0.6"/><rotate x="1" angle="30"/><translate y="0.6"/></transform>
        <bsdf type="twosided"><bsdf type="diffuse"><texture name="reflectance" type="mesh_attribute"><string name="name" value="vertex_color"/></texture></bsdf></bsdf></shape>
</scene>
