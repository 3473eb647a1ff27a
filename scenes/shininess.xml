<?xml version="1.0" encoding="utf-8"?>
<!-- Shininess: a grid of Phong spheres - exponent 5, 20, 80, 200 across, ks 0.1, 0.3, 0.6 down.
     The slides' shininess coefficient: small exponents give the broad highlight of plastic
     (5-10), large ones the tight highlight of metal (100-200). Columns, left to right:
     exponent 5, 20, 80, 200; rows, top to bottom: ks 0.1, 0.3, 0.6, with kd (a red) scaled
     down so that kd + ks = 0.9 in the red channel (the energy bound kd + ks <= 1). One point
     light from the upper left, a grey backdrop behind. With the energy-normalised lobe the
     highlight gets smaller and brighter as the exponent grows (its total stays ks); `local`
     and `global` differ in the spheres' shadows on the backdrop and in the glossy
     reflections of neighbouring spheres and of the backdrop, which grow with ks.

     Parameters: res, spp, ambient (local_phong's I_a), light (point intensity, rgb),
     light_pos (its position), lobe (phong | blinn, for every sphere).
-->
<scene version="3.0.0">
    <default name="res" value="256"/>
    <default name="spp" value="64"/>
    <default name="ambient" value="0.05"/>
    <default name="light" value="140, 140, 140"/>
    <default name="light_pos" value="-2.2, 2.6, 9"/>
    <default name="lobe" value="phong"/>

    <integrator type="local_phong">
        <string name="form" value="physical"/>
        <rgb name="ambient" value="$ambient"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="32"/>
        <string name="fov_axis" value="smaller"/>
        <transform name="to_world">
            <lookat origin="0, 0, 8" target="0, 0, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
        </film>
    </sensor>

    <emitter type="point" id="light">
        <point name="position" value="$light_pos"/>
        <rgb name="intensity" value="$light"/>
    </emitter>

    <!-- The backdrop: a grey wall 1.2 behind the spheres, facing them -->
    <shape type="rectangle" id="backdrop">
        <transform name="to_world">
            <scale value="6"/>
            <translate z="-1.2"/>
        </transform>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.55, 0.55, 0.57"/>
            <rgb name="specular_reflectance" value="0.0"/>
            <float name="exponent" value="1"/>
        </bsdf>
    </shape>

    <!-- The spheres (row = ks, column = exponent) -->
    <shape type="sphere" id="sphere_ks0.1_exp5">
        <point name="center" x="-1.575" y="1.05" z="0"/>
        <float name="radius" value="0.43"/>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.81, 0.114, 0.076"/>
            <rgb name="specular_reflectance" value="0.1"/>
            <float name="exponent" value="5"/>
            <string name="lobe" value="$lobe"/>
        </bsdf>
    </shape>
    <shape type="sphere" id="sphere_ks0.1_exp20">
        <point name="center" x="-0.525" y="1.05" z="0"/>
        <float name="radius" value="0.43"/>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.81, 0.114, 0.076"/>
            <rgb name="specular_reflectance" value="0.1"/>
            <float name="exponent" value="20"/>
            <string name="lobe" value="$lobe"/>
        </bsdf>
    </shape>
    <shape type="sphere" id="sphere_ks0.1_exp80">
        <point name="center" x="0.525" y="1.05" z="0"/>
        <float name="radius" value="0.43"/>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.81, 0.114, 0.076"/>
            <rgb name="specular_reflectance" value="0.1"/>
            <float name="exponent" value="80"/>
            <string name="lobe" value="$lobe"/>
        </bsdf>
    </shape>
    <shape type="sphere" id="sphere_ks0.1_exp200">
        <point name="center" x="1.575" y="1.05" z="0"/>
        <float name="radius" value="0.43"/>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.81, 0.114, 0.076"/>
            <rgb name="specular_reflectance" value="0.1"/>
            <float name="exponent" value="200"/>
            <string name="lobe" value="$lobe"/>
        </bsdf>
    </shape>
    <shape type="sphere" id="sphere_ks0.3_exp5">
        <point name="center" x="-1.575" y="0" z="0"/>
        <float name="radius" value="0.43"/>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.63, 0.089, 0.059"/>
            <rgb name="specular_reflectance" value="0.3"/>
            <float name="exponent" value="5"/>
            <string name="lobe" value="$lobe"/>
        </bsdf>
    </shape>
    <shape type="sphere" id="sphere_ks0.3_exp20">
        <point name="center" x="-0.525" y="0" z="0"/>
        <float name="radius" value="0.43"/>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.63, 0.089, 0.059"/>
            <rgb name="specular_reflectance" value="0.3"/>
            <float name="exponent" value="20"/>
            <string name="lobe" value="$lobe"/>
        </bsdf>
    </shape>
    <shape type="sphere" id="sphere_ks0.3_exp80">
        <point name="center" x="0.525" y="0" z="0"/>
        <float name="radius" value="0.43"/>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.63, 0.089, 0.059"/>
            <rgb name="specular_reflectance" value="0.3"/>
            <float name="exponent" value="80"/>
            <string name="lobe" value="$lobe"/>
        </bsdf>
    </shape>
    <shape type="sphere" id="sphere_ks0.3_exp200">
        <point name="center" x="1.575" y="0" z="0"/>
        <float name="radius" value="0.43"/>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.63, 0.089, 0.059"/>
            <rgb name="specular_reflectance" value="0.3"/>
            <float name="exponent" value="200"/>
            <string name="lobe" value="$lobe"/>
        </bsdf>
    </shape>
    <shape type="sphere" id="sphere_ks0.6_exp5">
        <point name="center" x="-1.575" y="-1.05" z="0"/>
        <float name="radius" value="0.43"/>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.36, 0.051, 0.034"/>
            <rgb name="specular_reflectance" value="0.6"/>
            <float name="exponent" value="5"/>
            <string name="lobe" value="$lobe"/>
        </bsdf>
    </shape>
    <shape type="sphere" id="sphere_ks0.6_exp20">
        <point name="center" x="-0.525" y="-1.05" z="0"/>
        <float name="radius" value="0.43"/>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.36, 0.051, 0.034"/>
            <rgb name="specular_reflectance" value="0.6"/>
            <float name="exponent" value="20"/>
            <string name="lobe" value="$lobe"/>
        </bsdf>
    </shape>
    <shape type="sphere" id="sphere_ks0.6_exp80">
        <point name="center" x="0.525" y="-1.05" z="0"/>
        <float name="radius" value="0.43"/>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.36, 0.051, 0.034"/>
            <rgb name="specular_reflectance" value="0.6"/>
            <float name="exponent" value="80"/>
            <string name="lobe" value="$lobe"/>
        </bsdf>
    </shape>
    <shape type="sphere" id="sphere_ks0.6_exp200">
        <point name="center" x="1.575" y="-1.05" z="0"/>
        <float name="radius" value="0.43"/>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.36, 0.051, 0.034"/>
            <rgb name="specular_reflectance" value="0.6"/>
            <float name="exponent" value="200"/>
            <string name="lobe" value="$lobe"/>
        </bsdf>
    </shape>
</scene>
