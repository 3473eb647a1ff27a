<?xml version="1.0" encoding="utf-8"?>
<!-- Included by include_bsdf.xml: a material defined in another file. -->
<scene version="3.0.0">
    <bsdf type="roughplastic" id="included">
        <rgb name="diffuse_reflectance" value="0.2, 0.5, 0.3"/>
        <float name="alpha" value="0.2"/>
    </bsdf>
</scene>
